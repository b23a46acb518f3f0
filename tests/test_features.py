"""Echo features, state packing and EMA normalisers (rfstudy.features)."""
from __future__ import annotations

import numpy as np
import pytest

from rfstudy.features import (EMANormaliser, distance_to_rho, echo_energy_db, pack_state, raw_conditioner,
                              real_two_channel, rms_normalise, unpack_state)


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
