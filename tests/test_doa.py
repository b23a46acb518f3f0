"""MUSIC, ESPRIT, LS amplitudes and distance from amplitude (rfstudy.estimators.doa)."""
from __future__ import annotations

import numpy as np
import pytest

from rfstudy.estimators import doa
from rfstudy.sim.array import dft_codebook, steering
from rfstudy.sim.echo import echo, probing_symbols, transmit
from rfstudy.core.params import load

T_S = 1e-3


def full_rank_block(n, n_slots, angles, gains, dopplers, noise_power, rng, power=1.0):
    """All n DFT beams with independent QPSK: X X^H / N ~ power * I (full rank)."""
    X = transmit(dft_codebook(n), np.full(n, power / n), probing_symbols(n, n_slots, rng))
    R = echo(X, angles, gains, dopplers, n_rx=n, slot_duration=T_S, noise_power=noise_power, rng=rng)
    return X, R


THREE = np.radians([-41.0, 3.5, 28.0])
GAINS = np.array([1.0, 0.7j, -0.8 + 0.3j])
DOPPLERS = np.array([2800.0, -1350.0, 410.0])       # aliased at T_s = 1 ms


@pytest.mark.parametrize("n_rx", [32, 16])
@pytest.mark.parametrize("estimator", ["music", "esprit_tls", "esprit_ls"])
def test_three_separated_targets_within_0p1_deg(n_rx, estimator):
    rng = np.random.default_rng(n_rx)
    _, R = full_rank_block(n_rx, 64, THREE, GAINS, DOPPLERS, 1e-5, rng)   # ~ +50 dB per element
    if estimator == "music":
        est = doa.music(R, 3)
    else:
        est = doa.esprit(R, 3, method=estimator.split("_")[1])
    assert est.shape == (3,) and np.all(np.diff(est) > 0)
    assert np.max(np.abs(np.degrees(est - THREE))) < 0.1


def test_music_refinement_is_not_grid_limited():
    rng = np.random.default_rng(1)
    off_grid = np.arcsin([-0.6, 0.1, 0.45])                 # 0.2-0.4 grid spacings off the grid
    _, R = full_rank_block(32, 64, off_grid, GAINS, DOPPLERS, 1e-5, rng)
    coarse = doa.music(R, 3, grid=64, refine_steps=0)      # grid spacing 2/64 in sin(theta)
    fine = doa.music(R, 3, grid=64)
    err_coarse = np.max(np.abs(np.degrees(coarse - off_grid)))
    err_fine = np.max(np.abs(np.degrees(fine - off_grid)))
    assert err_coarse > 0.2 and err_fine < 0.02


def test_music_resolves_two_targets_closer_than_the_beamwidth():
    n = 32
    beamwidth = np.degrees(2.0 / n)                        # null-to-peak spacing in sin(theta), ~3.6 deg
    angles = np.radians([10.0, 10.0 + 0.4 * beamwidth])
    rng = np.random.default_rng(7)
    _, R = full_rank_block(n, 64, angles, np.array([1.0, 0.9j]), np.array([120.0, -700.0]), 1e-7, rng)
    est = doa.music(R, 2)
    assert np.max(np.abs(np.degrees(est - angles))) < 0.1
    # ... which a beamformer cannot: the conventional spectrum has one peak between them
    grid, _ = doa.music_spectrum(R, 2)
    from rfstudy.sim.array import steering

    bf = np.sum(np.abs(steering(grid, n).conj() @ R) ** 2, axis=1)
    peaks = np.flatnonzero((bf > np.roll(bf, 1)) & (bf >= np.roll(bf, -1)) & (bf > 0.5 * bf.max()))
    assert len(peaks) == 1 and angles[0] < grid[peaks[0]] < angles[1]


@pytest.mark.parametrize("n_rx", [4, 16, 32])
def test_pure_noise_gives_finite_sorted_angles_of_the_right_length(n_rx):
    rng = np.random.default_rng(n_rx)
    R = (rng.standard_normal((n_rx, 16)) + 1j * rng.standard_normal((n_rx, 16))) / np.sqrt(2)
    for k in (1, n_rx // 2, n_rx - 1):  # grid=16 < K forces the evenly spaced fill
        for est in (doa.music(R, k), doa.esprit(R, k), doa.esprit(R, k, method="ls"),
                    doa.music(R, k, sector=np.pi / 3), doa.music(R, k, grid=16)):
            assert est.shape == (k,) and np.all(np.isfinite(est))
            assert np.all(np.abs(est) < np.pi / 2) and np.all(np.diff(est) >= 0)
        assert np.all(np.abs(doa.music(R, k, sector=np.pi / 3)) <= np.pi / 3 + 1e-12)
        assert np.all(np.abs(doa.esprit(R, k, sector=np.pi / 3)) <= np.pi / 3 + 1e-12)
    zero = np.zeros((n_rx, 8), complex)                    # no energy at all
    assert np.all(np.isfinite(doa.music(zero, n_rx - 1))) and doa.music(zero, n_rx - 1).shape == (n_rx - 1,)
    assert np.all(np.isfinite(doa.esprit(zero, n_rx - 1)))


def test_bad_arguments_raise():
    R = np.ones((8, 4), complex)
    with pytest.raises(ValueError):
        doa.music(R, 8)
    with pytest.raises(ValueError):
        doa.esprit(R, 9)
    with pytest.raises(ValueError, match="unknown ESPRIT method"):
        doa.esprit(R, 2, method="svd")
    with pytest.raises(ValueError, match="unknown DOA method"):
        doa.estimate_targets(R, np.ones((8, 4)), 2, load("ci"), method="capon")


def test_music_spectrum_peaks_at_the_targets():
    rng = np.random.default_rng(3)
    _, R = full_rank_block(16, 64, THREE, GAINS, DOPPLERS, 1e-4, rng)
    grid, P = doa.music_spectrum(R, 3, grid=4096)
    assert grid.shape == P.shape == (4096,) and np.all(P >= 1 - 1e-9) and np.all(np.diff(grid) > 0)
    # the three largest local maxima sit at the targets, 30 dB above the median level
    is_max = (P > np.roll(P, 1)) & (P >= np.roll(P, -1))
    top = np.sort(grid[is_max][np.argsort(P[is_max])[::-1][:3]])
    assert np.max(np.abs(np.degrees(top - THREE))) < 0.1
    assert np.min(P[is_max][np.argsort(P[is_max])[::-1][:3]]) > 1e3 * np.median(P)


def test_ls_distance_recovers_true_distances_unit_reflectivity():
    p = load("paper")
    lam = p.wavelength
    d_true = np.array([12.0, 27.0, 46.0])
    phases = np.exp(1j * np.array([0.3, 2.0, -1.1]))
    gains = (lam / (4 * np.pi * d_true)) ** 2 * phases     # |beta~| = 1: unit reflectivity
    rng = np.random.default_rng(11)
    n = p.system.n_rx
    X, R = full_rank_block(n, 64, THREE, gains, DOPPLERS, 1e-30, rng, power=p.tx_power_w)
    amp = doa.ls_amplitudes(R, X, THREE, noise_power=1e-30)
    assert np.allclose(amp.magnitude, np.abs(gains), rtol=1e-6)
    # per-slot amplitudes rotate with the (unknown, aliased) Doppler
    ok = np.isfinite(amp.per_slot[0])
    expected = gains[0] * np.exp(2j * np.pi * DOPPLERS[0] * np.arange(64) * T_S)
    assert np.allclose(amp.per_slot[0][ok], expected[ok], rtol=1e-6)
    d = doa.distance_from_amplitude(amp.magnitude, wavelength=lam, r_min=10.0, r_max=50.0)
    assert np.allclose(d, d_true, rtol=1e-6)


@pytest.mark.parametrize("method", ["esprit", "relax"])
def test_full_pipeline_distance_at_high_snr_with_offset(method):
    """estimate_targets: the paper's noise and power, +100 dB reflectivity offset -> accurate d
    (LS distances at ESPRIT's angles; relax: the angle-Doppler fit's own amplitudes)."""
    p = load("paper", **{"system.reflectivity_offset_db": 100.0})
    d_true = np.array([12.0, 27.0, 46.0])
    gains = 10 ** (100 / 20) * (p.wavelength / (4 * np.pi * d_true)) ** 2 * np.exp(1j * np.array([0.3, 2.0, -1.1]))
    rng = np.random.default_rng(5)
    X, R = full_rank_block(p.system.n_rx, p.system.n_slots, THREE, gains, DOPPLERS, p.noise_power_w, rng,
                           power=p.tx_power_w)
    est = doa.estimate_targets(R, X, 3, p, method=method)
    assert np.max(np.abs(np.degrees(est.angles - THREE))) < 0.05
    assert np.max(np.abs(est.distances - d_true) / d_true) < 0.01


def test_distance_clipping():
    d = doa.distance_from_amplitude(np.array([0.0, 1e-30, 1.0]), wavelength=0.01, r_min=10.0, r_max=50.0)
    assert np.array_equal(d, [50.0, 50.0, 10.0])


def beam_block(n, n_slots, beams_u, angles, gains, dopplers, noise_power, rng, power=1.0):
    """M DFT-like beams steered at sin(theta) = ``beams_u`` with QPSK (rank M, as the study's blocks)."""
    V = steering(np.arcsin(np.asarray(beams_u)), n)
    m = len(beams_u)
    X = transmit(V, np.full(m, power / m), probing_symbols(m, n_slots, rng))
    R = echo(X, angles, gains, dopplers, n_rx=n, slot_duration=T_S, noise_power=noise_power, rng=rng)
    return X, R


def _omega(f_hz):
    return np.angle(np.exp(2j * np.pi * np.asarray(f_hz) * T_S))


@pytest.mark.parametrize("full_rank", [True, False])
def test_relax_recovers_angles_dopplers_and_amplitudes(full_rank):
    rng = np.random.default_rng(2)
    if full_rank:
        X, R = full_rank_block(32, 64, THREE, GAINS, DOPPLERS, 1e-6, rng)
    else:
        X, R = beam_block(32, 64, np.sin(THREE), THREE, GAINS, DOPPLERS, 1e-6, rng)
    ad = doa.angle_doppler(R, X, 3, sector=np.radians(60.0))
    assert np.max(np.abs(np.degrees(ad.angles - THREE))) < 0.01
    assert np.max(np.abs(np.angle(np.exp(1j * (ad.omega - _omega(DOPPLERS)))))) < 2 * np.pi * 0.5 * T_S   # 0.5 Hz
    assert np.allclose(ad.beta, GAINS, rtol=1e-2)


def test_relax_with_transmit_and_receive_arrays_of_different_sizes():
    """N_t = 16 transmit antennas (all DFT beams), N_r = 32 receive: the transmit side's steering
    is its own, not the receive array's."""
    rng = np.random.default_rng(3)
    X = transmit(dft_codebook(16), np.full(16, 1 / 16), probing_symbols(16, 64, rng))
    R = echo(X, THREE, GAINS, DOPPLERS, n_rx=32, slot_duration=T_S, noise_power=1e-6, rng=rng)
    ad = doa.angle_doppler(R, X, 3, sector=np.radians(60.0))
    assert np.max(np.abs(np.degrees(ad.angles - THREE))) < 0.01
    assert np.allclose(ad.beta, GAINS, rtol=1e-2)


@pytest.mark.parametrize("n_tx", [32, 16])
def test_relax_local_search_equals_the_energy_point_by_point(n_tx):
    """The factored grid of the local search (centre times fixed offsets) gives the energy
    |F|^2/e of the textbook formula at every grid point (rfstudy.bench.doa's reference loop)."""
    from rfstudy.bench.doa import relax_energy_loop
    rng = np.random.default_rng(8)
    X = rng.standard_normal((n_tx, 64)) + 1j * rng.standard_normal((n_tx, 64))
    R = rng.standard_normal((2, 32, 64)) + 1j * rng.standard_normal((2, 32, 64))
    u0, w0 = np.array([0.31, -0.72]), np.array([1.3, -2.9])
    grid = doa._grid(0.05, 0.04, 7, 32, n_tx, 64)
    M, B = doa._energy(R, X, u0, w0, grid)
    for k in range(2):
        ref = relax_energy_loop(R[k], X, u0[k] + grid.du, w0[k] + grid.dw)
        assert np.allclose(M[k], ref, rtol=1e-12, atol=0)


def test_relax_separates_by_doppler_what_esprit_blurs():
    """Two targets 0.3 receive beamwidths apart with Dopplers 100 Hz apart (6.4 bins of 1/(N T_s))
    and a third far away, lit by 3 beams (a rank-3 block, as the study's), at a modest SNR: the
    receive covariance alone (ESPRIT) places the close pair worse than 0.2 deg in one of three
    blocks; the angle-Doppler fit stays within 0.1 deg in all three."""
    n, bw = 32, 2.0 / 32
    u = np.array([0.2, 0.2 + 0.3 * bw, -0.5])
    angles = np.sort(np.arcsin(u))
    gains = np.array([1.0, 0.8j, 0.5])
    dopplers = np.array([310.0, 410.0, -120.0])
    err_es, err_ad = [], []
    for seed in range(3):
        rng = np.random.default_rng(4 + seed)
        X, R = beam_block(n, 64, [0.2, 0.22, -0.5], np.arcsin(u), gains, dopplers, 1e-2, rng)
        err_es.append(np.max(np.abs(np.degrees(doa.esprit(R, 3) - angles))))
        err_ad.append(np.max(np.abs(np.degrees(doa.angle_doppler(R, X, 3).angles - angles))))
    assert max(err_es) > 0.2 and max(err_ad) < 0.1


def test_relax_refuses_the_whitened_echo():
    rng = np.random.default_rng(5)
    X, R = full_rank_block(32, 64, THREE, GAINS, DOPPLERS, 1e-4, rng)
    with pytest.raises(ValueError, match="relax"):
        doa.estimate_targets(R, X, 3, load("paper", **{"doa.clutter_suppression": "whiten"}), method="relax")
