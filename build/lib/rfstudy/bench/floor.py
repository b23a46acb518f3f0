"""Per-block cost of the C-DDPM at the paper's sizes as a fraction of the ``torch.mm`` floor.

``python -m rfstudy.bench floor [--profile paper] [--q 9] [--threads 0] [--mm-size 2048]
[--set KEY=VALUE ...]``

The *floor* of a block is the time its matrix products would take at the float32 FLOP rate that
``torch.mm`` reaches on two large square matrices on this machine with the same threads
(:func:`rfstudy.bench.sampler.matmul_flops`, measured before and after, the better kept). The
block's FLOPs are counted analytically from the Linear layers it runs:

- observe (Algorithm 1 lines 6-8): the VAE encoding of R~_l (one row) and the online ELBO update,
  ``vae.epochs_per_block`` epochs over the filled replay buffer: forward, gradient of the weights
  and gradient of the inputs of every layer (except the first, whose input needs no gradient);
- predict (lines 9-15): the guided sampler (:func:`rfstudy.models.ddpm.sampler_flops`);
- learn (lines 20-27, training blocks): ``ddpm.epochs_per_block`` epochs over the filled replay
  buffer B of the denoiser's forward and backward, counted the same way.

The blocks are timed as :func:`rfstudy.bench.cost.measure` times them (late training blocks with
the buffers filled with real rows as at block L_train, and inference blocks), per part from the
runner's own ``time_observe_s`` / ``time_predict_s`` / ``time_learn_s`` and as whole
``ClosedLoop.step`` calls (scene, echo and beam selection included). The fraction printed is
floor time / measured time, per part and for the whole block; the target is >= 60 % for the whole
block. The run-weighted fraction weighs the training and inference blocks as a paper run does
(L_train and L - L_train of them).
"""
from __future__ import annotations

import argparse
import os

from torch import nn


def _linears(module: nn.Module) -> list[nn.Linear]:
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def training_macs_per_row(module: nn.Module, no_input_grad: list[nn.Linear]) -> int:
    """Multiply-accumulates of one row's forward and backward through every Linear of ``module``:
    3 per weight (forward, weight gradient, input gradient), 2 for the layers in ``no_input_grad``
    (their input needs no gradient)."""
    skip = {id(m) for m in no_input_grad}
    return sum((2 if id(m) in skip else 3) * m.in_features * m.out_features for m in _linears(module))


def block_flops(tracker, *, vae_rows: int, ddpm_rows: int, training: bool) -> dict[str, float]:
    """Analytic FLOPs (2 per MAC) of one block's parts for a DDPMTracker with the given buffer fills."""
    from rfstudy.models.ddpm import sampler_flops

    p = tracker.params
    vae = tracker.vae.model
    fwd_vae = sum(m.in_features * m.out_features for m in _linears(vae.encoder))   # encode: 1 row
    train_vae = training_macs_per_row(vae, [vae.encoder[0]])
    observe = 2 * (fwd_vae + int(p.vae.epochs_per_block) * vae_rows * train_vae)
    den = tracker.model
    predict = sampler_flops(den, n_steps=int(p.ddpm.n_steps), n_samples=int(p.ddpm.n_samples), guided=True)
    learn = 0.0
    if training:
        per_row = training_macs_per_row(den, [den.time_mlp[0], den.cond_mlp[0], den.down[0]])
        learn = 2.0 * int(p.ddpm.epochs_per_block) * ddpm_rows * per_row
    return {"observe": float(observe), "predict": float(predict), "learn": float(learn)}


def main(argv=None) -> int:
    import torch

    from rfstudy.core.params import load, parse_overrides

    ap = argparse.ArgumentParser(prog="python -m rfstudy.bench floor", description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--q", type=int, default=0, help="Q (default scene.n_targets)")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0 = torch default)")
    ap.add_argument("--mm-size", type=int, default=2048)
    ap.add_argument("--late", type=int, default=2, help="late training blocks timed")
    ap.add_argument("--infer", type=int, default=3, help="inference blocks timed")
    ap.add_argument("--adam", default="", help="comma-separated optim.adam kinds measured one after the other in this "
                                               "run (e.g. foreach,fused); default: the profile's")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    base = load(args.profile, **parse_overrides("; ".join(args.set)))
    kinds = [k for k in args.adam.split(",") if k] or [str(base.optim.adam)]
    for kind in kinds:
        run_one(base.with_overrides(**{"optim.adam": kind}), args)
    return 0


def run_one(params, args) -> None:
    import statistics

    import torch

    from rfstudy.bench.cost import measure
    from rfstudy.bench.sampler import matmul_flops
    from rfstudy.trackers import make_tracker

    q = args.q or int(params.scene.n_targets)
    s = params.system
    print(f"floor: profile {params.profile}, C-DDPM, Q = {q}, K = {params.ddpm.n_samples}, T_d = {params.ddpm.n_steps}, "
          f"width {params.ddpm.hidden}, optim.adam {params.optim.adam}; torch {torch.get_num_threads()} thread(s); {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f} at start", flush=True)
    mm0 = matmul_flops(args.mm_size)
    m = measure(params, "ddpm", q, n_train=2, n_late=args.late, n_infer=args.infer)
    mm1 = matmul_flops(args.mm_size)
    mm = max(mm0, mm1)
    tracker = make_tracker("ddpm", params, q, seed=0)
    vae_rows = min(int(s.n_train_blocks), int(params.vae.buffer_size))
    ddpm_rows = min(int(s.n_train_blocks), int(params.ddpm.buffer_size))
    print(f"  torch.mm {args.mm_size}^2 fp32: {mm / 1e9:.1f} GFLOP/s (before {mm0 / 1e9:.1f}, after {mm1 / 1e9:.1f}); "
          f"buffers as at block L_train = {s.n_train_blocks}: VAE {vae_rows} rows, B {ddpm_rows} rows "
          f"(fill/capacity {m['fills']})")
    out = {}
    for phase, training, blocks in (("training", True, m["late_s"]), ("inference", False, m["infer_s"])):
        fl = block_flops(tracker, vae_rows=vae_rows, ddpm_rows=ddpm_rows, training=training)
        parts = m["parts"]["late" if training else "infer"]
        t_block = statistics.median(blocks)
        total = sum(fl.values())
        print(f"  {phase} block: {t_block * 1e3:8.1f} ms, {total / 1e9:6.2f} GFLOP -> floor "
              f"{total / mm * 1e3:7.1f} ms: {100 * total / mm / t_block:5.1f} % of the floor (whole block)")
        for part in ("observe", "predict", "learn"):
            if fl[part] == 0:
                continue
            t = parts[part]
            print(f"    {part:8s} {t * 1e3:8.1f} ms  {fl[part] / 1e9:6.2f} GFLOP  {100 * fl[part] / mm / t:5.1f} % "
                  f"({ {'observe': 'VAE encode + online ELBO update', 'predict': 'guided sampler', 'learn': 'DDPM training'}[part]})")
        out[phase] = (t_block, total)
    n_tr, n_inf = int(s.n_train_blocks), int(s.n_blocks) - int(s.n_train_blocks)
    t_run = n_tr * out["training"][0] + n_inf * out["inference"][0]
    f_run = n_tr * out["training"][1] + n_inf * out["inference"][1]
    print(f"  paper run ({n_tr} training + {n_inf} inference blocks): {100 * f_run / mm / t_run:5.1f} % of the floor "
          f"(target >= 60 %); load average {os.getloadavg()[0]:.2f} at the end", flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
