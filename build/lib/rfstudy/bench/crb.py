"""Angle CRBs (rfstudy.estimators.bounds): statistical efficiency of MUSIC / ESPRIT against the receive-only
bound, the full bound's gain, and the cost per block against a dense reference, in one run.

``python -m rfstudy.bench crb [--trials 2000] [--blocks 8]``

1. One target at 20 dB per antenna and slot, 16 x 16 antennas, 64 slots, random full-rank
   (Gaussian) probing, a random Doppler: Monte Carlo variance of ``doa.music`` and ``doa.esprit``
   over ``--trials`` blocks against the mean receive-only CRB, and the mean receive-only over the
   mean full CRB. The sampling error of a variance ratio is about sqrt(2 / trials).
2. Paper sizes (32 x 32 antennas, 64 slots, Q = 9 targets, 100 clutter patches, 8 DFT beams): the
   per-block time of :func:`rfstudy.estimators.bounds.angle_crbs` (both bounds, clutter as interference,
   batched) against a dense full-CRB reference that forms the 2048 x 2048 covariance, the
   Jacobian by central differences of :func:`rfstudy.sim.echo.echo` and solves; both give the same
   bound (the largest relative difference is printed).
"""
from __future__ import annotations

import argparse

import numpy as np

from rfstudy.estimators import bounds, doa
from rfstudy.sim.array import dft_codebook, steering
from rfstudy.bench import wall_times
from rfstudy.sim.echo import echo, probing_symbols, transmit

TS = 1e-3


def efficiency(trials: int, rng) -> dict[str, float]:
    n, n_slots, th = 16, 64, np.radians(17.0)
    err_m, err_e, rx, full = [], [], [], []
    kw = dict(n_rx=n, slot_duration=TS, noise_power=1.0)
    for _ in range(trials):
        X = (rng.standard_normal((n, n_slots)) + 1j * rng.standard_normal((n, n_slots))) / np.sqrt(2)
        beta = np.sqrt(100.0 * n) * np.exp(2j * np.pi * rng.random())       # 20 dB per antenna and slot
        f = rng.normal(0.0, 20.0)
        R = echo(X, [th], [beta], [f], n_rx=n, slot_duration=TS, noise_power=1.0, rng=rng)
        err_m.append(doa.music(R, 1)[0] - th)
        err_e.append(doa.esprit(R, 1)[0] - th)
        c = bounds.angle_crbs(X, [th], [beta], [f], **kw)
        rx.append(c["rx"][0])
        full.append(c["full"][0])
    return {"music": np.mean(np.square(err_m)) / np.mean(rx), "esprit": np.mean(np.square(err_e)) / np.mean(rx),
            "rx_over_full": np.mean(rx) / np.mean(full)}


def dense_full_crb(X, th, beta, f, c_ang, c_pow, c_dop, n_rx, sigma2):
    """Reference: dense C (N_r N square), Jacobian by central differences, Fisher matrix, inverse."""
    def mu(e, q):
        return echo(X, e[:q], e[2 * q:3 * q] + 1j * e[3 * q:], e[q:2 * q], n_rx=n_rx, slot_duration=TS,
                    noise_power=0.0, rng=None).ravel(order="F")
    q = th.size
    eta = np.concatenate([th, f, beta.real, beta.imag])
    steps = np.concatenate([np.full(q, 1e-7), np.full(q, 1e-4), 1e-7 * np.abs(np.concatenate([beta, beta]))])
    J = np.stack([(mu(eta + h * e, q) - mu(eta - h * e, q)) / (2 * h) for h, e in zip(steps, np.eye(eta.size))], 1)
    G = np.stack([np.sqrt(p) * echo(X, [a], [1.0], [d], n_rx=n_rx, slot_duration=TS, noise_power=0.0,
                                    rng=None).ravel(order="F") for a, p, d in zip(c_ang, c_pow, c_dop)], 1)
    C = np.eye(J.shape[0]) + G @ G.conj().T / sigma2                    # in units of the noise
    F = 2.0 * np.real(J.conj().T @ np.linalg.solve(C, J)) / sigma2
    s = 1.0 / np.sqrt(np.diag(F))                                        # Jacobi scaling before the inverse
    return (np.diag(np.linalg.inv(F * s[:, None] * s[None, :])) * s ** 2)[:q]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rfstudy.bench crb")
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--blocks", type=int, default=8)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    eff = efficiency(a.trials, rng)
    tol = np.sqrt(2.0 / a.trials)
    print(f"one target, 20 dB per antenna and slot, 16 x 16 antennas, 64 slots, random probing, {a.trials} trials "
          f"(sampling error of a ratio ~ {tol:.3f}):")
    print(f"  MUSIC variance / receive-only CRB : {eff['music']:.3f}")
    print(f"  ESPRIT variance / receive-only CRB: {eff['esprit']:.3f}")
    print(f"  receive-only CRB / full CRB       : {eff['rx_over_full']:.3f}")

    n, n_slots, q, p = 32, 64, 9, 100
    cb = dft_codebook(n)
    Xs, args = [], []
    for _ in range(a.blocks):
        beams = rng.choice(np.arange(6, 27), 8, replace=False)
        X = transmit(cb[beams], np.full(8, 20.0 / 8), probing_symbols(8, n_slots, rng))
        th = rng.uniform(-1.0, 1.0, q)
        beta = 1e-5 * np.exp(2j * np.pi * rng.random(q))
        f = rng.normal(0, 100, q)
        c_ang = rng.uniform(-1.0, 1.0, p)
        illum = np.mean(np.abs(steering(c_ang, n).conj() @ X) ** 2)       # mean |a_t^H s[n]|^2 over patches
        cl = (c_ang, np.full(p, 10 ** 3.5 * 1e-12 * n / (p * illum)), rng.normal(0, 5, p))   # 35 dB CNR per sample
        Xs.append(X)
        args.append((th, beta, f, cl))
    Xb = np.stack(Xs)
    thb, bb, fb = (np.stack([x[i] for x in args]) for i in range(3))
    clb = tuple(np.stack([x[3][i] for x in args]) for i in range(3))
    kw = dict(n_rx=n, slot_duration=TS, noise_power=1e-12)
    got = bounds.angle_crbs(Xb, thb, bb, fb, clutter=clb, **kw)
    t_fast = np.median(wall_times(lambda: bounds.angle_crbs(Xb, thb, bb, fb, clutter=clb, **kw), 3)) / a.blocks
    n_ref = min(2, a.blocks)
    ref = [dense_full_crb(Xs[i], *args[i][:3], *args[i][3], n, 1e-12) for i in range(n_ref)]
    t_ref = np.median(wall_times(lambda: dense_full_crb(Xs[0], *args[0][:3], *args[0][3], n, 1e-12), 1))
    diff = max(float(np.max(np.abs(got["full"][i] / ref[i] - 1))) for i in range(n_ref))
    print(f"paper sizes (32 x 32, 64 slots, Q = {q}, {p} clutter patches):")
    print(f"  rfstudy.estimators.bounds.angle_crbs (both bounds, batched): {t_fast * 1e3:8.2f} ms/block")
    print(f"  dense full-CRB reference (2048 x 2048 C)        : {t_ref * 1e3:8.2f} ms/block")
    print(f"  speed-up {t_ref / t_fast:.0f}x; largest relative difference of the full bound {diff:.1e}")
    return 0 if diff < 1e-3 and abs(eff["music"] - 1) < 4 * tol else 1
