"""Echo features, state packing and EMA normalisers (rfstudy.estimators.features)."""
from __future__ import annotations

import numpy as np
import pytest

from rfstudy.sim.array import steering
from rfstudy.sim.echo import probing_symbols, transmit
from rfstudy.estimators.features import (EMANormaliser, distance_to_rho, echo_energy_db, pack_state, raw_conditioner,
                              real_two_channel, rms_normalise, rms_normalise_two_channel, unpack_state,
                              vae_input, vae_input_shape)
from rfstudy.core.params import ParamsError, load


def complex_normal(rng, shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


def test_rms_normalisation_unit_mean_square_and_scale_invariance():
    rng = np.random.default_rng(0)
    R = complex_normal(rng, (5, 8, 16)) * np.array([1e-9, 1e-3, 1.0, 7.0, 1e4])[:, None, None]
    Rt = rms_normalise(R)
    assert Rt.shape == (5, 2, 8, 16) and Rt.dtype == np.float32
    np.testing.assert_allclose(np.mean(Rt.astype(float) ** 2, axis=(1, 2, 3)), 1.0, rtol=1e-5)
    np.testing.assert_allclose(rms_normalise(R[2] * 123.0), Rt[2], rtol=1e-5, atol=1e-6)  # removes the scale
    np.testing.assert_array_equal(real_two_channel(R)[:, 1], R.imag)
    assert np.all(rms_normalise(np.zeros((4, 4), complex)) == 0)


def test_vae_input_shapes_and_raw_is_the_paper():
    rng = np.random.default_rng(2)
    n_rx, n_tx, n = 6, 10, 24
    R, X = complex_normal(rng, (3, n_rx, n)), complex_normal(rng, (3, n_tx, n))
    for kind, shape in (("raw", (2, n_rx, n)), ("beamspace", (1, n_rx, n)), ("covariance", (2, n_rx, n_rx))):
        assert vae_input_shape(kind, n_rx=n_rx, n_tx=n_tx, n_slots=n) == shape
        v = vae_input(R, X, kind)
        assert v.shape == (3,) + shape and np.isrealobj(v)
        v_tilde = rms_normalise_two_channel(v)                   # eq:vae_rms_norm on the chosen input
        np.testing.assert_allclose(np.mean(v_tilde.astype(float) ** 2, axis=(1, 2, 3)), 1.0, rtol=1e-5)
        np.testing.assert_array_equal(vae_input(R[1], X[1], kind), v[1])   # batch = per block
    np.testing.assert_array_equal(rms_normalise_two_channel(vae_input(R, None, "raw")), rms_normalise(R))
    b = vae_input(R, None, "beamspace")[:, 0]
    u = (2.0 * np.arange(n_rx) / n_rx + 1.0) % 2.0 - 1.0                 # DFT receive beams, sin theta_j
    A = steering(np.arcsin(u), n_rx)
    np.testing.assert_allclose(b, np.abs(A.conj() @ R) / np.sqrt(n), atol=1e-12)   # |a_r(theta_j)^H r[n]| / sqrt(N)
    c = vae_input(R, None, "covariance")
    cov = c[:, 0] + 1j * c[:, 1]
    np.testing.assert_allclose(cov, np.conj(np.swapaxes(cov, 1, 2)))         # Hermitian
    assert np.all(np.linalg.eigvalsh(cov) > -1e-12)                          # positive semi-definite
    with pytest.raises(ValueError, match="unknown echo input"):
        vae_input(R, X, "bogus")
    assert load("ci").features.echo_input == "raw"
    with pytest.raises(ParamsError, match="echo_input"):
        load("ci", **{"features.echo_input": "bogus"})


def test_beamspace_input_is_free_of_the_doppler_phase():
    """One target alone in its receive beam: |F^H R| is the same at any Doppler (raw echo and the
    zero-Doppler matched filter R X^H / N are not; the latter loses > 10 dB at 1.5 m/s)."""
    from rfstudy.sim.echo import echo
    rng = np.random.default_rng(4)
    n_rx, n_tx, n, ts = 8, 16, 64, 1e-3
    V = steering(np.radians([-10.0, 0.0, 12.0]), n_tx)
    X = transmit(V, np.full(3, 1 / 3), probing_symbols(3, n, rng))
    th = np.array([np.radians(5.0)])
    R0, R1 = (echo(X, th, np.array([1.0 + 0j]), np.array([f]), n_rx=n_rx, slot_duration=ts, noise_power=0.0, rng=None)
              for f in (0.0, 280.0))
    np.testing.assert_allclose(vae_input(R1, X, "beamspace"), vae_input(R0, X, "beamspace"), atol=1e-12)
    assert np.linalg.norm(R1 - R0) > 0.5 * np.linalg.norm(R0)
    loss_db = 10 * np.log10(np.sum(np.abs(R0 @ X.conj().T) ** 2) / np.sum(np.abs(R1 @ X.conj().T) ** 2))
    assert loss_db > 10.0


def test_covariance_input_is_free_of_the_probing_symbols():
    """R = H X with the same channel H and two independent QPSK symbol draws: the raw echoes differ
    completely, while R R^H / N -> H V P V^H H^H when N >> N_t."""
    kind = "covariance"
    rng = np.random.default_rng(3)
    n_rx, n_tx, n_beams, n = 8, 16, 4, 4096
    angles = np.radians([-40.0, -5.0, 30.0])
    gains = complex_normal(rng, 3)
    H = steering(angles, n_rx).T @ (gains[:, None] * steering(angles, n_tx).conj())   # sum_q b_q a_r a_t^H
    V = steering(np.radians([-40.0, -10.0, 10.0, 30.0]), n_tx)                       # (M_s, N_t) beams
    P = np.array([0.1, 0.2, 0.3, 0.4])
    Xs = [transmit(V, P, probing_symbols(n_beams, n, np.random.default_rng(s))) for s in (10, 11)]
    Rs = [H @ X for X in Xs]
    ins = [rms_normalise_two_channel(vae_input(R, X, kind)) for R, X in zip(Rs, Xs)]
    raw = [rms_normalise(R) for R in Rs]
    rel = lambda a, b: np.linalg.norm(a - b) / np.linalg.norm(b)     # noqa: E731
    assert rel(raw[0], raw[1]) > 1.0                                  # the raw echo follows the symbols
    assert rel(ins[0], ins[1]) < 0.1                                  # the chosen input does not
    G = (V.T * P) @ V.conj()                                          # sum_m P_m v_m v_m^H
    limit = H @ G @ H.conj().T
    assert rel(ins[0], rms_normalise(limit)) < 0.1


def test_echo_energy_known_answer():
    R = np.full((4, 8), 1e-3 * np.exp(0.3j))          # |R|^2 = 1e-6 W everywhere -> -60 dB
    assert echo_energy_db(R) == pytest.approx(-60.0)
    assert echo_energy_db(np.stack([R, 10 * R])).tolist() == pytest.approx([-60.0, -40.0])
    c = raw_conditioner(np.ones(3), -60.0)
    assert c.tolist() == [1, 1, 1, -60.0]


def test_state_packing_round_trip_is_exact():
    rng = np.random.default_rng(1)
    angles = rng.uniform(-np.pi + 1e-9, np.pi, (50, 7))
    d = rng.uniform(10.0, 50.0, (50, 7))
    x = pack_state(angles, d, d_min=10.0, d_max=50.0)
    assert x.shape == (50, 21)
    np.testing.assert_allclose(x[:, :7] ** 2 + x[:, 7:14] ** 2, 1.0, rtol=1e-14)
    a2, d2 = unpack_state(x, d_min=10.0, d_max=50.0)
    np.testing.assert_allclose(a2, angles, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d2, d, rtol=1e-13)
    assert distance_to_rho([10.0, 50.0], d_min=10.0, d_max=50.0).tolist() == pytest.approx([0.0, 1.0])
    with pytest.raises(ValueError):
        unpack_state(np.zeros(4), d_min=10.0, d_max=50.0)


def test_ema_is_exact_running_statistics_during_warm_up():
    """With r_n = max(rate, 1/n) the first 1/rate updates are the exact running mean and variance."""
    rng = np.random.default_rng(2)
    x = rng.normal([3.0, -1.0], [2.0, 0.5], size=(300, 2))
    ema = EMANormaliser(2, rate=1e-3, eps=0.0)
    ema.update(x)
    np.testing.assert_allclose(ema.mean, x.mean(0), rtol=1e-12)
    np.testing.assert_allclose(ema.var, x.var(0), rtol=1e-10)
    y = rng.normal(size=(5, 2))
    np.testing.assert_allclose(ema.inverse(ema(y)), y, rtol=1e-12)
    np.testing.assert_allclose(ema(x).mean(0), 0.0, atol=1e-12)


def test_ema_converges_on_a_stationary_stream():
    """After a level shift, the EMA (rate r) forgets the old level and tracks mu, sigma of the new
    stream. At stationarity the EMA mean has std sigma sqrt(r / (2 - r)) and the EMA variance about
    sigma^2 sqrt(2 r / (2 - r)) (Gaussian stream); the tolerances are 5 of those."""
    rng = np.random.default_rng(3)
    r, mu, sigma = 0.01, np.array([-80.0, 0.5, 4.0]), np.array([3.0, 0.1, 1.0])
    ema = EMANormaliser(3, rate=r, eps=1e-6)
    ema.update(rng.normal(0.0, 1.0, size=(500, 3)))                  # another stream first
    ema.update(rng.normal(mu, sigma, size=(3000, 3)))
    np.testing.assert_array_less(np.abs(ema.mean - mu), 5 * sigma * np.sqrt(r / (2 - r)))
    np.testing.assert_array_less(np.abs(ema.var / sigma ** 2 - 1), 5 * np.sqrt(2 * r / (2 - r)))
    state = ema.state_dict()
    other = EMANormaliser(3, rate=0.5, eps=0.0)
    other.load_state_dict(state)
    np.testing.assert_array_equal(other.mean, ema.mean)
    assert other.count == ema.count and other.rate == r
    with pytest.raises(ValueError):
        EMANormaliser(3, rate=0.0, eps=1e-6)
