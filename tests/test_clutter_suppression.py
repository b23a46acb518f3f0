"""``doa.clutter_suppression: cancel`` (rfstudy.estimators.doa.cancel_static): the near-zero-Doppler
LS fit on the known probing removes static clutter exactly and leaves a moving target's echo,
less the share of the regressors; MUSIC/ESPRIT then see the targets."""
from __future__ import annotations

import numpy as np
import pytest

from rfstudy.bench.doa import monostatic_reference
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


# doa.clutter_suppression: monostatic ---------------------------------------------------------------
@pytest.mark.parametrize("n_tx, n_rx, n_slots, n_beams, terms", [(32, 32, 64, 8, 5), (16, 16, 16, 4, 3), (8, 12, 20, 3, 2)])
def test_the_structured_monostatic_fit_is_the_least_squares_fit(n_tx, n_rx, n_slots, n_beams, terms):
    rng = np.random.default_rng(n_tx + terms)
    X = _probing(rng, n_tx, n_beams, n_slots)
    Y = rng.standard_normal((n_rx, n_slots)) + 1j * rng.standard_normal((n_rx, n_slots))
    H = doa.slow_basis(n_slots, terms)
    assert np.allclose(H @ H.T, np.eye(terms), atol=1e-12)
    fast, dense = doa.cancel_monostatic(Y, X, H), monostatic_reference(Y, X, H)
    assert np.abs(fast - dense).max() < 1e-6 * np.abs(Y).max()       # the ridge of 1e-10 (doa._psd_solver)


def _patches(rng, X, n_patches=100, doppler_std_hz=5.0, slot_s=1e-3):
    n = X.shape[1]
    angles = rng.uniform(-np.pi / 3, np.pi / 3, n_patches)
    gains = rng.standard_normal(n_patches) + 1j * rng.standard_normal(n_patches)
    f = rng.normal(0.0, doppler_std_hz, n_patches)
    return sum(g * np.outer(steering(a, 32), steering(a, 32).conj() @ X) * np.exp(2j * np.pi * fp * slot_s * np.arange(n))
               for a, g, fp in zip(angles, gains, f))


def test_the_monostatic_fit_takes_the_clutter_and_leaves_a_moving_target():
    """100 patches with the paper's 5 Hz Doppler spread go to below -45 dB with 5 terms, while a
    target 12 bins away keeps over 80 % of its power (the regressors are 315 of the 2048
    dimensions); cancel_static, to reach the clutter, keeps under a fifth of it."""
    rng = np.random.default_rng(3)
    X = _probing(rng)
    n = X.shape[1]
    C = _patches(rng, X)
    H = doa.slow_basis(n, 5)
    left = np.linalg.norm(doa.cancel_monostatic(C, X, H)) ** 2 / np.linalg.norm(C) ** 2
    assert 10 * np.log10(left) < -45, 10 * np.log10(left)
    a = steering(np.radians(20.0), 32)
    target = np.outer(a, a.conj() @ X) * np.exp(2j * np.pi * 12.0 * np.arange(n) / n)
    kept = np.linalg.norm(doa.cancel_monostatic(target, X, H)) ** 2 / np.linalg.norm(target) ** 2
    kept_static = np.linalg.norm(doa.cancel_static(target, X, 3)) ** 2 / np.linalg.norm(target) ** 2
    assert kept > 0.8 and kept_static < 0.2, (kept, kept_static)
    # a static scatterer is clutter to it, exactly
    static = np.outer(a, a.conj() @ X)
    assert np.abs(doa.cancel_monostatic(static, X, doa.slow_basis(n, 1))).max() < 1e-6 * np.abs(static).max()


def _lit(rng, angles_deg, n_slots=64):
    """X with codebook-like beams towards ``angles_deg`` and QPSK symbols."""
    V = steering(np.radians(angles_deg), 32).T
    S = (rng.choice([-1, 1], (len(angles_deg), n_slots)) + 1j * rng.choice([-1, 1], (len(angles_deg), n_slots))) / np.sqrt(2)
    return V @ S


def test_the_alternating_rounds_give_back_the_weak_targets_a_strong_targets_leakage_hides():
    """A target 20 dB above three weak ones among 100 patches (5 terms): the clutter fit takes a few per cent
    of the strong target's echo and spreads it over the array, so ESPRIT on the fit's residual
    puts estimates next to the strong target and misses weak ones; with the targets taken out
    before the clutter is fitted again (doa.monostatic_iterations), it finds every one."""
    p = load("quick").with_overrides(**{"doa.clutter_suppression": "monostatic", "doa.monostatic_terms": 5})
    truth_deg = [-35.0, -12.0, 8.0, 31.0]
    truth = np.radians(truth_deg)
    found = {0: 0, 3: 0}
    for seed in range(8):
        rng = np.random.default_rng(seed)
        X = _lit(rng, truth_deg + [-50.0, 20.0, 45.0, 0.0])
        n = X.shape[1]
        echo = sum(g * np.outer(steering(t, 32), steering(t, 32).conj() @ X) * np.exp(2j * np.pi * f * 1e-3 * np.arange(n))
                   for t, g, f in zip(truth, [10.0, 1.0, 1.0, 1.0], [170.0, -230.0, 310.0, 140.0]))
        echo = echo + _patches(rng, X) + 1e-3 * (rng.standard_normal(echo.shape) + 1j * rng.standard_normal(echo.shape))
        for rounds in found:
            est = doa.estimate_targets(echo, X, 4, p.with_overrides(**{"doa.monostatic_iterations": rounds}), method="esprit")
            found[rounds] += int((np.degrees(np.abs(truth[:, None] - est.angles[None, :]).min(1)) < 1.0).sum())
    assert found[3] == 32 and found[0] <= 20, found


def test_the_projection_of_rank_one_echoes_is_the_projection_of_their_matrices():
    rng = np.random.default_rng(5)
    X = rng.standard_normal((8, 24)) + 1j * rng.standard_normal((8, 24))
    fit = doa.MonostaticClutter(X, 6, doa.slow_basis(24, 3))
    p = rng.standard_normal((4, 6)) + 1j * rng.standard_normal((4, 6))
    u = rng.standard_normal((4, 24)) + 1j * rng.standard_normal((4, 24))
    ref = np.stack([fit.project(np.outer(a, b)) for a, b in zip(p, u)])
    np.testing.assert_allclose(fit.project_outer(p, u), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


# doa.clutter_suppression: whiten -------------------------------------------------------------------
def test_whitened_music_is_music_on_white_noise_and_whitening_finds_targets_among_static_clutter():
    rng = np.random.default_rng(2)
    truth = np.radians([-20.0, 10.0, 35.0])
    A = steering(truth, 32).T
    R = A @ (rng.standard_normal((3, 64)) + 1j * rng.standard_normal((3, 64)))
    R = R + 0.01 * (rng.standard_normal(R.shape) + 1j * rng.standard_normal(R.shape))
    np.testing.assert_allclose(doa.music_whitened(R, 3, np.eye(32) * 7.0), doa.music(R, 3), atol=np.radians(0.01))
    # the test above's scene: three moving targets among 40 static patches 30 dB stronger
    p = load("quick", **{"doa.clutter_suppression": "whiten"})
    X = _probing(rng)
    n = X.shape[1]
    echo = sum(np.outer(steering(t, 32), steering(t, 32).conj() @ X) * np.exp(2j * np.pi * f * np.arange(n) / n)
               for t, f in zip(truth, (10.0, -14.0, 20.0)))
    echo = echo + 30 * sum(np.outer(steering(c, 32), steering(c, 32).conj() @ X) * rng.standard_normal()
                           for c in np.radians(rng.uniform(-60, 60, 40)))
    echo = echo + 0.01 * (rng.standard_normal(echo.shape) + 1j * rng.standard_normal(echo.shape))
    W = doa.clutter_whitening(echo, X, p)
    np.testing.assert_allclose(W, W.conj().T, atol=1e-9 * np.abs(W).max())    # Hermitian, (R_c + s2 I)^(-1/2)
    est = doa.estimate_targets(echo, X, 3, p, method="music")
    none = doa.estimate_targets(echo, X, 3, p.with_overrides(**{"doa.clutter_suppression": "none"}), method="music")
    err = lambda e: np.degrees(np.abs(np.sort(e.angles) - np.sort(truth))).max()   # noqa: E731
    assert err(est) < 1.0 < err(none), (err(est), err(none))
    with pytest.raises(ValueError, match="MUSIC only"):
        doa.estimate_targets(echo, X, 3, p, method="esprit")
