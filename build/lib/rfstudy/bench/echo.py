"""Echo synthesis time per block: the vectorised :func:`rfstudy.sim.echo.echo` against a plain Python
loop over slots and scatterers, measured in the same run.

``python -m rfstudy.bench echo [--profile paper] [--repeats 50] [--loop-repeats 3]``

Sizes are the profile's (paper: N_t = N_r = 32, N = 64, Q = 9 targets + N_c = 100 clutter patches).
Both versions get the same X and scatterers; their maximum relative difference is printed with the
times. The speed-up is the ratio of the best times (the least disturbed by other processes); the
ratio of the medians is printed too. Exit status 0 when the speed-up is at least 50x.
"""
from __future__ import annotations

import argparse
import os

import numpy as np

from rfstudy.bench import wall_times
from rfstudy.sim.array import steering
from rfstudy.sim.echo import echo, equal_powers
from rfstudy.core.params import load
from rfstudy.core.runtime import limit_threads
from rfstudy.sim.scene import Scene, initial_beams, simulate_block
from rfstudy.core.seeds import block_generators


def echo_loop(X, angles, gains, dopplers, *, n_rx, slot_duration, noise):
    """Reference: eq:vector-echo-mono-dopp by a plain loop over slots n and scatterers s."""
    n_tx, n_slots = X.shape
    R = np.zeros((n_rx, n_slots), dtype=complex)
    a_t = [steering(th, n_tx) for th in angles]        # steering vectors computed once (a fair reference)
    a_r = [steering(th, n_rx) for th in angles]
    for n in range(n_slots):
        t = n * slot_duration
        for s in range(len(angles)):
            R[:, n] += gains[s] * np.exp(2j * np.pi * dopplers[s] * t) * a_r[s] * (a_t[s].conj() @ X[:, n])
    return R + noise


def _best(fn, repeats):
    times = wall_times(fn, repeats)
    return float(times.min()), float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m rfstudy.bench echo", description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="paper")
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--loop-repeats", type=int, default=3)
    a = ap.parse_args(argv)
    limit_threads()
    P = load(a.profile)
    sy = P.system
    scene = Scene(P, seed=0)
    X = simulate_block(scene, initial_beams(P), equal_powers(P)).transmit
    rng_noise = block_generators(0, 0)[1]
    parts = [scene.target_scatterers(), scene.clutter_scatterers(X)]
    ang, gain, dop = (np.concatenate(x) for x in zip(*parts))
    kw = dict(n_rx=sy.n_rx, slot_duration=sy.slot_duration_s)
    # same noise for both: the noiseless parts must agree to rounding
    noise = echo(X, [], [], [], noise_power=P.noise_power_w, rng=np.random.default_rng(1), **kw)
    R_vec = echo(X, ang, gain, dop, noise_power=0.0, rng=None, **kw) + noise
    R_loop = echo_loop(X, ang, gain, dop, noise=noise, **kw)
    err = float(np.max(np.abs(R_vec - R_loop)) / np.max(np.abs(R_vec)))

    vec_best, vec_med = _best(lambda: echo(X, ang, gain, dop, noise_power=P.noise_power_w,
                                           rng=rng_noise, **kw), a.repeats)
    scene_best, _ = _best(lambda: scene.echo(X, rng=rng_noise), a.repeats)
    loop_best, loop_med = _best(lambda: echo_loop(X, ang, gain, dop, noise=noise, **kw), a.loop_repeats)
    print(f"profile {P.profile}: Nt={sy.n_tx} Nr={sy.n_rx} N={sy.n_slots} "
          f"scatterers={ang.size} (Q={scene.n_targets} targets + N_c={P.clutter.n_patches} clutter)")
    print(f"vectorised rfstudy.sim.echo.echo : {vec_best * 1e3:8.3f} ms/block (best of {a.repeats}; median {vec_med * 1e3:.3f})")
    print(f"Scene.echo (incl. scaling)   : {scene_best * 1e3:8.3f} ms/block (best of {a.repeats})")
    print(f"python loop (slots x scat.)  : {loop_best * 1e3:8.3f} ms/block (best of {a.loop_repeats}; median {loop_med * 1e3:.3f})")
    print(f"speed-up loop / vectorised   : {loop_best / vec_best:8.1f}x  (required >= 50x)")
    print(f"speed-up of the medians      : {loop_med / vec_med:8.1f}x")
    print(f"max relative difference      : {err:.2e}")
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '(unset)')} (tiny matmuls slow down by "
          "~30x when BLAS threads compete for busy cores; set it to 1 on a shared machine)")
    return 0 if loop_best / vec_best >= 50 and err < 1e-9 else 1
