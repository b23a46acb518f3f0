"""MUSIC and ESPRIT time per block against a straightforward grid-only, loop-based MUSIC, measured in
the same run; the monostatic clutter fit (``doa.clutter_suppression: monostatic``) against least
squares on its explicit regressors; and the time to score a 5000-block, Q = 15 run with every metric.

``python -m rfstudy.bench doa [--nr 32] [--slots 64] [--q 9] [--blocks 20] [--grid 2048]``

Each block: Q targets at random well-separated angles in the sector, all N_r DFT beams with QPSK
(full rank), unknown Dopplers, 30 dB per-element SNR. The reference evaluates the pseudo-spectrum
angle by angle in a Python loop on a grid uniform in theta and picks the Q largest local maxima,
with no refinement; its error is grid-limited. Angle RMSE against the truth is printed for all.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from rfstudy.bench import wall_times
from rfstudy.estimators import doa, metrics
from rfstudy.sim.array import dft_codebook, steering
from rfstudy.sim.echo import echo, probing_symbols, transmit
from rfstudy.core.params import load


def monostatic_reference(echo_, X, basis):
    """The reference of :class:`rfstudy.estimators.doa.MonostaticClutter`: the regressors
    E_m X h_k built one diagonal at a time and the echo's least-squares fit on them
    (``numpy.linalg.lstsq``); returns the echo minus the fit."""
    nr, n = echo_.shape
    nt = X.shape[0]
    atoms = []
    for m in range(-(nt - 1), nr):
        shifted = np.zeros((nr, n), complex)
        for i in range(nr):
            if 0 <= i - m < nt:
                shifted[i] = X[i - m]
        atoms += [(shifted * h).ravel() for h in basis]
    A = np.array(atoms).T
    c = np.linalg.lstsq(A, echo_.ravel(), rcond=1e-10)[0]
    return echo_ - (A @ c).reshape(nr, n)


def music_loop(R, n_sources, grid=2048):
    """Reference MUSIC: covariance, eigenvectors, then a Python loop over grid angles and peaks."""
    n_rx, n_slots = R.shape
    C = R @ R.conj().T / n_slots
    _, V = np.linalg.eigh(C)
    En = V[:, : n_rx - n_sources]                          # noise subspace (smallest eigenvalues)
    theta = np.linspace(-np.pi / 2, np.pi / 2, grid, endpoint=False) + np.pi / (2 * grid)
    P = np.empty(grid)
    for g in range(grid):                                  # pseudo-spectrum angle by angle
        a = steering(theta[g], n_rx)
        P[g] = 1.0 / np.real(np.vdot(En.conj().T @ a, En.conj().T @ a))
    peaks = []
    for g in range(1, grid - 1):                           # local maxima, one by one
        if P[g] > P[g - 1] and P[g] >= P[g + 1]:
            peaks.append((P[g], theta[g]))
    peaks.sort(reverse=True)
    est = [t for _, t in peaks[:n_sources]]
    est += [0.0] * (n_sources - len(est))
    return np.sort(np.array(est))


def _blocks(nr, n_slots, q, n_blocks, rng):
    X_all, R_all, truth = [], [], []
    for _ in range(n_blocks):
        # well separated: Q angles on a jittered grid over the sector
        base = np.linspace(-np.pi / 3, np.pi / 3, q)
        th = np.sort(base + rng.uniform(-0.3, 0.3, q) * (base[1] - base[0]))
        X = transmit(dft_codebook(nr), np.full(nr, 1.0 / nr), probing_symbols(nr, n_slots, rng))
        gains = np.exp(1j * rng.uniform(0, 2 * np.pi, q))
        R = echo(X, th, gains, rng.uniform(-3000, 3000, q), n_rx=nr, slot_duration=1e-3,
                 noise_power=1e-3 / nr, rng=rng)
        X_all.append(X), R_all.append(R), truth.append(th)
    return X_all, R_all, np.array(truth)


def _time(fn, items, repeats=3):
    """Best over ``repeats`` passes of the mean time per item (robust to a shared, busy machine)."""
    out = [fn(R) for R in items]                           # warm-up
    def one_pass():
        for R in items:
            fn(R)
    return wall_times(one_pass, repeats).min() / len(items), np.array(out)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m rfstudy.bench doa", description=__doc__.splitlines()[0])
    ap.add_argument("--nr", type=int, default=32)
    ap.add_argument("--slots", type=int, default=64)
    ap.add_argument("--q", type=int, default=9)
    ap.add_argument("--blocks", type=int, default=20)
    ap.add_argument("--grid", type=int, default=2048)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    _, R_all, truth = _blocks(a.nr, a.slots, a.q, a.blocks, rng)

    t_music, est_music = _time(lambda R: doa.music(R, a.q, grid=a.grid), R_all)
    t_esprit, est_esprit = _time(lambda R: doa.esprit(R, a.q), R_all)
    t_ref, est_ref = _time(lambda R: music_loop(R, a.q, grid=a.grid), R_all[: max(2, a.blocks // 4)], repeats=1)

    def rmse(est):
        return float(np.degrees(np.sqrt(np.mean((est - truth[: len(est)]) ** 2))))

    print(f"Nr={a.nr} N={a.slots} Q={a.q} grid={a.grid} blocks={a.blocks} (full-rank transmit, 30 dB/element)")
    print(f"rfstudy.estimators.doa.music  : {t_music * 1e3:8.3f} ms/block  angle RMSE {rmse(est_music):.4f} deg")
    print(f"rfstudy.estimators.doa.esprit : {t_esprit * 1e3:8.3f} ms/block  angle RMSE {rmse(est_esprit):.4f} deg")
    print(f"reference loop MUSIC (grid only): {t_ref * 1e3:8.3f} ms/block  angle RMSE {rmse(est_ref):.4f} deg")
    print(f"speed-up reference / music  : {t_ref / t_music:8.1f}x")
    print(f"speed-up reference / esprit : {t_ref / t_esprit:8.1f}x")

    # the monostatic clutter fit: M_s = 8 DFT beams, 100 static patches, the default slow basis
    P = load("quick")
    ms, terms = P.system.n_beams, P.doa.monostatic_terms
    cb = dft_codebook(a.nr)
    blocks = []
    for _ in range(a.blocks):
        X = transmit(cb[rng.choice(a.nr, ms, replace=False)], np.full(ms, 1.0 / ms), probing_symbols(ms, a.slots, rng))
        ang = rng.uniform(-np.pi / 3, np.pi / 3, 100)
        blocks.append((X, echo(X, ang, rng.standard_normal(100) + 1j * rng.standard_normal(100), rng.normal(0, 5, 100),
                               n_rx=a.nr, slot_duration=1e-3, noise_power=1e-3, rng=rng)))
    H = doa.slow_basis(a.slots, terms)
    t_fast, fast = _time(lambda b: doa.cancel_monostatic(b[1], b[0], H), blocks)
    t_dense, dense = _time(lambda b: monostatic_reference(b[1], b[0], H), blocks[: max(2, a.blocks // 4)], repeats=1)
    agree = max(float(np.abs(f - d).max() / np.abs(b[1]).max()) for f, d, b in zip(fast, dense, blocks))
    print(f"doa.cancel_monostatic ({terms} terms, M_s = {ms} DFT beams): {t_fast * 1e3:8.3f} ms/block, "
          f"least squares on the regressors {t_dense * 1e3:8.3f} ms/block: {t_dense / t_fast:.1f}x; "
          f"largest difference {agree:.1e} of the echo")

    # metrics: a 5000-block, Q = 15 run scored with every metric (RSSE by index and assignment, GOSPA)
    P = load("paper")
    B, Q = 5000, 15
    ta, td = rng.uniform(-1, 1, (B, Q)), rng.uniform(10, 50, (B, Q))
    ea, ed = ta + 0.05 * rng.standard_normal((B, Q)), td + 3 * rng.standard_normal((B, Q))
    t0 = time.perf_counter()
    metrics.score(ta, ea, td, ed, P)
    t_score = time.perf_counter() - t0
    print(f"metrics.score, {B} blocks x Q={Q}: {t_score:.3f} s (RSSE by index + assignment + GOSPA)")
    return 0 if t_ref > t_music and t_dense > t_fast and agree < 1e-6 and t_score < 1.0 else 1
