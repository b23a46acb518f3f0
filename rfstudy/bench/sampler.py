"""Benchmark of the guided DDPM sampler at the paper's sizes (Q = 9, K = 128, T_d = 200, width 512).

``python -m rfstudy.bench sampler [--q 9] [--k 128] [--steps 200] [--hidden 512] [--repeats 3]``
prints the time per block (one guided sampling call), the achieved FLOP/s of its Linear layers
(counted analytically by :func:`rfstudy.models.ddpm.sampler_flops`), the measured float32
matrix-multiply throughput of the same machine with the same threads (torch.mm of large square
matrices), and their ratio. The target on the CPU is a ratio of at least 0.6 (exit status 1 below it).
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
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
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
