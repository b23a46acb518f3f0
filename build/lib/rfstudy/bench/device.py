"""One paper-size block of every learned method on a device, checked against the CPU.

``python -m rfstudy.bench device [--device auto] [--profile paper] [--q 9] [--methods ddpm,cnn]
[--rtol 1e-3] [--set KEY=VALUE ...]``

For each learned method (``ddpm``, ``cnn``) two closed loops with the same seed are built at the
profile's sizes, one with ``ddpm.device``/``cnn.device`` = cpu and one on ``--device`` (``auto``:
CUDA when present), and both run two blocks: block 0 (training: observe with the online VAE
update, predict, learn) and block 1 (inference). Printed per device: the wall time of each part
of each block (the runner's ``time_observe_s`` / ``time_predict_s`` / ``time_learn_s``) and of the
whole block.

Checks against the CPU (the initial weights are drawn on the CPU, so both loops start from the
same model):

* *deterministic forward passes* on the same inputs, before any training: the VAE posterior mean
  of block 0's echo, the denoiser's eps_psi(x, t, c) on a fixed batch (DDPM) or the regressor's
  output (CNN); max |difference| / max |CPU value| <= ``--rtol`` (default 1e-3: GPU matrix
  products reorder sums, and cuDNN convolutions may use TF32);
* *the samples*: the generators live on the device, so the random streams differ between CPU and
  GPU and only the distributions can agree: the DDPM's sample mean of each angle after block 1
  must agree within 5 standard errors of the difference of two K-sample means. (The trained CNN
  is not compared: its minibatches come from the device's generator too.)

Exit status 1 when a check fails. With no GPU the "device" is the CPU again and the checks are
trivially met: the run then only times the CPU (say so when reporting).
"""
from __future__ import annotations

import argparse

import numpy as np


def _rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-30))


def _loop(params, method: str, q: int, device: str):
    from rfstudy.study.closed_loop import ClosedLoop

    p = params.with_overrides(**{"ddpm.device": device, "cnn.device": device, "system.n_train_blocks": 1,
                                 "system.n_blocks": 2})
    return ClosedLoop(p, method, q, 0)


def _forward_checks(cpu_loop, dev_loop, method: str) -> dict[str, float]:
    """Deterministic forward passes of the untrained models on identical inputs."""
    import torch

    from rfstudy.estimators.features import rms_normalise_two_channel, vae_input
    from rfstudy.sim.scene import simulate_block

    tc, td = cpu_loop.tracker, dev_loop.tracker
    blk = simulate_block(cpu_loop.scene.__class__(cpu_loop.params, cpu_loop.n_targets, seed=0),
                         cpu_loop.beams, cpu_loop.powers)
    echo = rms_normalise_two_channel(vae_input(blk.echo, blk.transmit, cpu_loop.params.features.echo_input))
    out = {"vae_encode": _rel(td.vae.encode(echo), tc.vae.encode(echo))}
    g = torch.Generator().manual_seed(0)
    c = torch.randn((64, tc.cond_dim), generator=g)
    with torch.inference_mode():
        if method == "ddpm":
            x = torch.randn((64, tc.state_dim), generator=g)
            t = torch.randint(1, tc.schedule.n_steps + 1, (64,), generator=g)
            yc = tc.model.eval()(x, t, c)
            yd = td.model.eval()(x.to(td.device), t.to(td.device), c.to(td.device)).cpu()
            out["denoiser_forward"] = _rel(yd, yc)
        else:
            yc = tc.model.eval()(c)
            yd = td.model.eval()(c.to(td.device)).cpu()
            out["cnn_forward"] = _rel(yd, yc)
    return out


def main(argv=None) -> int:
    import torch

    from rfstudy.models import resolve_device
    from rfstudy.core.params import load, parse_overrides

    ap = argparse.ArgumentParser(prog="python -m rfstudy.bench device", description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--q", type=int, default=0, help="Q (default scene.n_targets)")
    ap.add_argument("--methods", default="ddpm,cnn")
    ap.add_argument("--rtol", type=float, default=1e-3)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    params = load(args.profile, **parse_overrides("; ".join(args.set)))
    device = resolve_device(args.device)
    q = args.q or int(params.scene.n_targets)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU (no GPU here)" \
        if not torch.cuda.is_available() else "CPU"
    print(f"device: {device} = {name}; profile {params.profile}, Q = {q}; torch {torch.__version__}, "
          f"{torch.get_num_threads()} CPU thread(s)", flush=True)
    ok = True
    for method in [m for m in args.methods.split(",") if m]:
        loops = {"cpu": _loop(params, method, q, "cpu"), str(device): _loop(params, method, q, device.type)}
        checks = _forward_checks(loops["cpu"], loops[str(device)], method)
        rows = {}
        for dev, lp in loops.items():
            r0, r1 = lp.step(), lp.step()
            if device.type == "cuda":
                torch.cuda.synchronize()
            rows[dev] = (r0, r1)
            for label, r in (("block 0 (training)", r0), ("block 1 (inference)", r1)):
                print(f"  {method:5s} {dev:6s} {label:20s} observe {r['time_observe_s'] * 1e3:8.1f} ms  predict "
                      f"{r['time_predict_s'] * 1e3:8.1f} ms  learn {r['time_learn_s'] * 1e3:8.1f} ms  block "
                      f"{r['time_s'] * 1e3:8.1f} ms", flush=True)
        for k, v in checks.items():
            passed = v <= args.rtol
            ok &= passed
            print(f"  {method:5s} check {k:18s} max rel. difference {v:.2e} (<= {args.rtol:g}: {'ok' if passed else 'FAIL'})")
        if method == "ddpm":
            k = int(params.ddpm.n_samples)
            preds = {dev: lp.last_prediction for dev, lp in loops.items()}
            a_c, a_d = preds["cpu"].angles, preds[str(device)].angles
            se = np.sqrt(a_c.var(axis=0) / k + a_d.var(axis=0) / k)
            z = float(np.max(np.abs(a_c.mean(axis=0) - a_d.mean(axis=0)) / np.maximum(se, 1e-12)))
            passed = z <= 5.0 or str(device) == "cpu"
            ok &= passed
            print(f"  {method:5s} check sample means (block 1, angles): max |difference| = {z:.2f} standard errors "
                  f"(<= 5: {'ok' if passed else 'FAIL'})")
    if device.type == "cpu":
        print("note: no GPU was used (CUDA unavailable or --device cpu): the checks compare the CPU with itself")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
