"""MUSIC and ESPRIT time per block against a straightforward grid-only, loop-based MUSIC, measured in
the same run; the angle-Doppler fit (``relax``) on the study's rank-M blocks against ESPRIT on the
same blocks, and its local search against the energy evaluated point by point; the monostatic clutter fit (``doa.clutter_suppression: monostatic``) against least
squares on its explicit regressors; and the time to score a 5000-block, Q = 15 run with every metric.

``python -m rfstudy.bench doa [--nr 32] [--slots 64] [--q 9] [--blocks 20] [--grid 2048]``

Each block: Q targets at random well-separated angles in the sector, all N_r DFT beams with QPSK
(full rank), unknown Dopplers, 30 dB per-element SNR. The reference evaluates the pseudo-spectrum
angle by angle in a Python loop on a grid uniform in theta and picks the Q largest local maxima,
with no refinement; its error is grid-limited. Angle RMSE against the truth is printed for all.

The ``relax`` blocks are the study's kind: M = 8 DFT beams with QPSK (rank 8), six of them on
targets, Q targets at random in the sector with random Dopplers, the noise of the full-rank
blocks. Its reference is the local search's energy :math:`|F|^2/e` computed grid point by grid point
from the textbook formula (:func:`relax_energy_loop`, steering vectors and Doppler phases built at
every point), against the factored grid of :func:`rfstudy.estimators.doa._energy`.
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


def relax_energy_loop(R, X, us, ws):
    r"""Reference of the angle-Doppler fit's local search: for one residual ``R`` ``(N_r, N)``, the
    energy one scatterer removes at every (u, omega) of the grid ``us`` x ``ws``,
    :math:`|F|^2/e` with :math:`F = \sum_n \overline{c_u[n]}e^{-j\omega n}\mathbf a_r(u)^H\mathbf r[n]`,
    :math:`c_u[n] = \mathbf a_t(u)^H\mathbf x[n]` and :math:`e = \sum_n |c_u[n]|^2`, one point at a time."""
    n = np.arange(R.shape[1])
    out = np.empty((len(us), len(ws)))
    for i, u in enumerate(us):
        th = np.arcsin(u)
        c = steering(th, X.shape[0]).conj() @ X
        y = (steering(th, R.shape[0]).conj() @ R) * c.conj()
        for j, w in enumerate(ws):
            out[i, j] = abs(np.sum(y * np.exp(-1j * w * n))) ** 2 / np.sum(np.abs(c) ** 2)
    return out


def beam_blocks(nr, n_slots, q, n_blocks, rng, n_beams=8, lit=6):
    """Blocks of the study's kind for ``relax``: ``n_beams`` DFT beams with QPSK, ``lit`` of them at
    targets; returns ``[(X, R)]`` and the true angles ``(n_blocks, q)``."""
    cb = dft_codebook(nr)
    blocks, truth = [], []
    for _ in range(n_blocks):
        th = np.sort(rng.uniform(-np.pi / 3, np.pi / 3, q))
        on = np.rint((np.sin(th[rng.permutation(q)[:lit]]) + 1.0) * nr / 2).astype(int) % nr
        rest = rng.permutation(np.setdiff1d(np.arange(nr), on))[: n_beams - len(set(on))]
        beams = np.concatenate([np.unique(on), rest])
        X = transmit(cb[beams], np.full(n_beams, 1.0 / n_beams), probing_symbols(n_beams, n_slots, rng))
        R = echo(X, th, np.exp(1j * rng.uniform(0, 2 * np.pi, q)), rng.uniform(-3000, 3000, q), n_rx=nr,
                 slot_duration=1e-3, noise_power=1e-3 / nr, rng=rng)
        blocks.append((X, R)), truth.append(th)
    return blocks, np.array(truth)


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

    # the angle-Doppler fit on rank-8 blocks, against ESPRIT on the same blocks; its local search
    # (one 7 x 7 grid) against the energy point by point
    blocks, truth8 = beam_blocks(a.nr, a.slots, a.q, a.blocks, rng)
    t_relax, est_relax = _time(lambda b: doa.angle_doppler(b[1], b[0], a.q, sector=np.pi / 3).angles, blocks)
    t_esp8, est_esp8 = _time(lambda b: doa.esprit(b[1], a.q, sector=np.pi / 3), blocks)
    lit = np.abs(np.degrees(est_relax - truth8)) < 1.0
    X, R = blocks[0]
    grid = doa._grid(2.0 / (4 * a.nr), 2 * np.pi / (4 * a.slots), 7, a.nr, X.shape[0], a.slots)
    u0, w0 = np.sin(truth8[0, :1]), np.zeros(1)
    t_grid = wall_times(lambda: doa._energy(R[None], X, u0, w0, grid), 20).min()
    t_point = wall_times(lambda: relax_energy_loop(R, X, u0 + grid.du, w0 + grid.dw), 3).min()
    ref = relax_energy_loop(R, X, u0 + grid.du, w0 + grid.dw)
    gap = float(np.max(np.abs(doa._energy(R[None], X, u0, w0, grid)[0][0] - ref)) / np.max(ref))
    print(f"doa.angle_doppler (relax, M = 8 DFT beams, 6 on targets): {t_relax * 1e3:8.3f} ms/block, "
          f"ESPRIT on the same blocks {t_esp8 * 1e3:.3f} ms/block ({t_relax / t_esp8:.0f}x); "
          f"targets within 1 deg: relax {lit.mean():.1%}, ESPRIT {(np.abs(np.degrees(est_esp8 - truth8)) < 1.0).mean():.1%}")
    print(f"relax's local search, one 7 x 7 grid: {t_grid * 1e6:8.1f} us factored, {t_point * 1e6:.1f} us point by point: "
          f"{t_point / t_grid:.1f}x; largest difference {gap:.1e} of the peak")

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
    return 0 if t_ref > t_music and t_dense > t_fast and agree < 1e-6 and t_point > t_grid and gap < 1e-9 and t_score < 1.0 else 1
