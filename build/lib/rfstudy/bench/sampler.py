"""Benchmark of the guided DDPM sampler at the paper's sizes (Q = 9, K = 128, T_d = 200, width 512).

``python -m rfstudy.bench sampler [--q 9] [--k 128] [--steps 200] [--hidden 512] [--repeats 3]``
prints the time per block (one guided sampling call), the achieved FLOP/s of its Linear layers
(counted analytically by :func:`rfstudy.models.ddpm.sampler_flops`), the measured float32
matrix-multiply throughput of the same machine with the same threads (torch.mm of large square
matrices), and their ratio. The target on the CPU is a ratio of at least 0.6 (exit status 1 below it).

``--per-target`` times ``ddpm_plus``'s sampler instead (G = Q conditioners, one row each, K
samples: :func:`rfstudy.trackers.plus.tracker.per_target_sample` at the quick profile's sizes,
T_d = 50, K = 32, width 128) side by side with the reference loop through the plain
``Denoiser.forward`` (the embeddings recomputed at every step), on the same noise, and prints
the speed-up and the largest difference of the draws.
"""
from __future__ import annotations

import argparse

import torch

from rfstudy.bench import wall_times
from rfstudy.models import resolve_device
from rfstudy.models.ddpm import Denoiser, Schedule, sample, sampler_flops


def matmul_flops(n: int = 2048, *, repeats: int = 5, device="cpu") -> float:
    """Best-of-``repeats`` float32 FLOP/s of ``torch.mm`` on two (n, n) matrices (2 n^3 FLOPs)."""
    g = torch.Generator(device=device).manual_seed(0)
    a = torch.randn((n, n), generator=g, device=device)
    b = torch.randn((n, n), generator=g, device=device)
    torch.mm(a, b)
    best = wall_times(lambda: torch.mm(a, b), repeats, sync=lambda: _sync(device)).min()
    return 2.0 * n ** 3 / best


def _sync(device) -> None:
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


def time_sampler(*, q: int = 9, k: int = 128, steps: int = 200, hidden: int = 512, n_levels: int = 2,
                 time_embed_dim: int = 128, cond_dim: int = 129, repeats: int = 3, device="cpu") -> dict:
    """Best-of-``repeats`` wall time of one guided sampling call and its analytic FLOPs."""
    g = torch.Generator(device=device).manual_seed(0)
    model = Denoiser(3 * q, cond_dim, hidden=hidden, n_levels=n_levels, time_embed_dim=time_embed_dim).to(device)
    schedule = Schedule(steps, tau_start=1e-4, tau_end=1e-2, device=device)
    c = torch.randn((cond_dim,), generator=g, device=device)
    sample(model, schedule, c, n_samples=k, guidance_weight=3.0, generator=g)  # warm-up
    best = wall_times(lambda: sample(model, schedule, c, n_samples=k, guidance_weight=3.0, generator=g),
                      repeats, sync=lambda: _sync(device)).min()
    flops = sampler_flops(model, n_steps=steps, n_samples=k, guided=True)
    return {"seconds": best, "flops": flops, "flop_per_s": flops / best}


def time_per_target(*, q: int = 9, k: int = 32, steps: int = 50, hidden: int = 128, cond_dim: int = 19,
                    guidance_weight: float = 0.0, repeats: int = 3) -> dict:
    """Best-of-``repeats`` wall time of ``per_target_sample`` and of the reference loop through the
    plain forward (the same draws up to float rounding), and the largest difference of the draws."""
    from rfstudy.models.sampling import DDPMScheduler, guided_sample, needs_unconditional
    from rfstudy.trackers.plus.tracker import per_target_sample

    g = torch.Generator().manual_seed(0)
    model = Denoiser(3, cond_dim, hidden=hidden, n_levels=2, time_embed_dim=64).eval()
    schedule = Schedule(steps, tau_start=1e-4, tau_end=0.2)
    conds = torch.randn((q, cond_dim), generator=g)
    unconditional = needs_unconditional(guidance_weight)

    @torch.inference_mode()
    def reference(seed: int) -> torch.Tensor:
        c = conds.repeat(k, 1)

        def denoise(x, t, unc):
            tt = torch.full((k * q,), t, dtype=torch.long)
            return model(x, tt, c), (model(x, tt, None) if unc else None)
        return guided_sample(denoise, DDPMScheduler(schedule), (k * q, 3), guidance_weight=guidance_weight,
                             generator=torch.Generator().manual_seed(seed), device=conds.device).view(k, q, 3)

    def fast(seed: int) -> torch.Tensor:
        with torch.inference_mode():
            return per_target_sample(model, schedule, conds, n_samples=k, guidance_weight=guidance_weight,
                                     generator=torch.Generator().manual_seed(seed))
    diff = float((fast(1) - reference(1)).abs().max())
    t_fast = wall_times(lambda: fast(2), repeats).min()
    t_ref = wall_times(lambda: reference(2), repeats).min()
    return {"fast_s": t_fast, "reference_s": t_ref, "speedup": t_ref / t_fast, "max_abs_diff": diff,
            "guided": unconditional}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rfstudy.bench sampler", description=__doc__.splitlines()[0])
    ap.add_argument("--q", type=int, default=9)
    ap.add_argument("--k", type=int, default=128)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--hidden", type=int, default=512)
    ap.add_argument("--levels", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--mm-size", type=int, default=2048)
    ap.add_argument("--device", default="cpu", choices=["auto", "cpu", "cuda"])
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch default)")
    ap.add_argument("--per-target", action="store_true", help="ddpm_plus's sampler against the plain-forward loop")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.per_target:
        k = args.k if args.k != 128 else 32
        steps = args.steps if args.steps != 200 else 50
        hidden = args.hidden if args.hidden != 512 else 128
        print(f"ddpm_plus per-target sampler  G={args.q} K={k} T_d={steps} width={hidden} threads={torch.get_num_threads()}")
        for w in (0.0, 2.0):
            r = time_per_target(q=args.q, k=k, steps=steps, hidden=hidden, guidance_weight=w, repeats=args.repeats)
            print(f"  w = {w:g}: planned rows {r['fast_s'] * 1e3:8.1f} ms, plain forward {r['reference_s'] * 1e3:8.1f} ms, "
                  f"speed-up {r['speedup']:5.2f}, largest difference of the draws {r['max_abs_diff']:.1e}")
        return 0
    device = resolve_device(args.device)
    mm = matmul_flops(args.mm_size, device=device)
    res = time_sampler(q=args.q, k=args.k, steps=args.steps, hidden=args.hidden, n_levels=args.levels,
                       repeats=args.repeats, device=device)
    mm_after = matmul_flops(args.mm_size, device=device)   # bracket the sampler: the machine is shared
    mm = max(mm, mm_after)
    ratio = res["flop_per_s"] / mm
    print(f"guided sampler  Q={args.q} K={args.k} T_d={args.steps} width={args.hidden} levels={args.levels} "
          f"device={device} threads={torch.get_num_threads()}")
    print(f"  time per block        {res['seconds'] * 1e3:10.1f} ms")
    print(f"  Linear FLOPs/block    {res['flops'] / 1e9:10.2f} GFLOP")
    print(f"  achieved              {res['flop_per_s'] / 1e9:10.1f} GFLOP/s")
    print(f"  torch.mm {args.mm_size}^2 fp32   {mm / 1e9:10.1f} GFLOP/s")
    print(f"  ratio                 {ratio:10.2f}  (target >= 0.60 on the CPU)")
    return 0 if ratio >= 0.6 or device.type != "cpu" else 1


if __name__ == "__main__":
    main()
