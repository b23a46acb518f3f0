"""Beam-selection benchmark: eq:beam-score over the codebook for K samples of Q targets at the
paper's sizes (K = 128, Q = 9, N_s = N_t = 32), vectorised (rfstudy.estimators.beams.beam_scores) against a
plain Python loop over beams, samples and targets, in the same run; prints both and the ratio.

``python -m rfstudy.bench beams [--k 128] [--q 9] [--n 32] [--repeat 20]``
"""
from __future__ import annotations

import argparse

import numpy as np

from rfstudy.bench import wall_times
from rfstudy.sim.array import dft_codebook
from rfstudy.estimators.beams import beam_scores


def reference_scores(angles, distances, codebook) -> np.ndarray:
    """eq:beam-score by plain loops (the reference of the benchmark and of the ratio)."""
    n_s, n_t = codebook.shape
    k_idx = np.arange(n_t)
    out = np.zeros(n_s)
    for s in range(n_s):
        for k in range(angles.shape[0]):
            for q in range(angles.shape[1]):
                a = np.exp(1j * np.pi * k_idx * np.sin(angles[k, q])) / np.sqrt(n_t)
                out[s] += distances[k, q] ** 4 * abs(np.vdot(a, codebook[s])) ** 2
    return out / angles.shape[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rfstudy.bench beams", description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=int, default=128)
    ap.add_argument("--q", type=int, default=9)
    ap.add_argument("--n", type=int, default=32)
    ap.add_argument("--repeat", type=int, default=20)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    angles = rng.uniform(-np.pi / 3, np.pi / 3, (a.k, a.q))
    dist = rng.uniform(10, 50, (a.k, a.q))
    C = dft_codebook(a.n)
    np.testing.assert_allclose(beam_scores(angles, dist, C), reference_scores(angles, dist, C), rtol=1e-9)
    t_vec = wall_times(lambda: beam_scores(angles, dist, C), a.repeat).min()
    t_ref = wall_times(lambda: reference_scores(angles, dist, C), max(1, a.repeat // 10)).min()
    print(f"beam score, K={a.k} Q={a.q} N_s=N_t={a.n}: vectorised {t_vec * 1e3:.3f} ms, "
          f"reference loop {t_ref * 1e3:.1f} ms, ratio {t_ref / t_vec:.0f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
