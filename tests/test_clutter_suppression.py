"""``doa.clutter_suppression: cancel`` (rfstudy.estimators.doa.cancel_static): the near-zero-Doppler
LS fit on the known probing removes static clutter exactly and leaves a moving target's echo,
less the share of the regressors; MUSIC/ESPRIT then see the targets."""
from __future__ import annotations

import numpy as np
import pytest

from rfstudy.core.params import load
from rfstudy.estimators import doa
from rfstudy.sim.array import steering


def _probing(rng, n_tx=32, n_beams=8, n_slots=64):
    V = np.linalg.qr(rng.standard_normal((n_tx, n_beams)) + 1j * rng.standard_normal((n_tx, n_beams)))[0]
    S = (rng.choice([-1, 1], (n_beams, n_slots)) + 1j * rng.choice([-1, 1], (n_beams, n_slots))) / np.sqrt(2)
    return V @ S                                                      # X (N_t, N)


def test_static_and_slowly_varying_clutter_go_and_a_moving_target_stays():
    rng = np.random.default_rng(0)
    X = _probing(rng)
    n = X.shape[1]
    G = rng.standard_normal((32, 32)) + 1j * rng.standard_normal((32, 32))   # any static channel
    assert np.abs(doa.cancel_static(G @ X, X, 0)).max() < 1e-9 * np.abs(G @ X).max()
    drift = np.exp(2j * np.pi * 1.0 * np.arange(n) / n)                       # one bin of Doppler
    assert np.abs(doa.cancel_static((G @ X) * drift, X, 2)).max() < 1e-9 * np.abs(G @ X).max()
    a_r, a_t = steering(np.radians(20.0), 32), steering(np.radians(20.0), 32)
    target = np.outer(a_r, a_t.conj() @ X) * np.exp(2j * np.pi * 12.0 * np.arange(n) / n)   # 12 bins (~187 Hz)
    kept = np.linalg.norm(doa.cancel_static(target, X, 2)) ** 2 / np.linalg.norm(target) ** 2
    share = 5 * 8 / n                                                 # (2K + 1) M_s / N of its power goes
    assert abs(kept - (1 - share)) < 0.2, kept


@pytest.mark.parametrize("method", ["esprit", "music"])
def test_the_angles_come_from_the_echo_without_its_static_part(method):
    rng = np.random.default_rng(1)
    p = load("quick")                                                  # N = 64 slots, M_s = 8
    X = _probing(rng)
    n = X.shape[1]
    truth = np.radians([-30.0, 10.0, 40.0])
    echo = sum(np.outer(steering(t, 32), steering(t, 32).conj() @ X) * np.exp(2j * np.pi * f * np.arange(n) / n)
               for t, f in zip(truth, (10.0, -14.0, 20.0)))
    clutter_angles = np.radians(rng.uniform(-60, 60, 40))
    echo = echo + 30 * sum(np.outer(steering(c, 32), steering(c, 32).conj() @ X) * rng.standard_normal()
                           for c in clutter_angles)                   # 40 static patches, 30 dB stronger
    echo = echo + 0.01 * (rng.standard_normal(echo.shape) + 1j * rng.standard_normal(echo.shape))
    err = {}
    for mode in ("none", "cancel"):
        q = p.with_overrides(**{"doa.clutter_suppression": mode})
        est = doa.estimate_targets(echo, X, 3, q, method=method)
        err[mode] = np.degrees(np.abs(np.sort(est.angles) - np.sort(truth))).max()
    assert err["cancel"] < 0.5 < err["none"], err
