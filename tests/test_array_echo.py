"""Array, codebook, transmit and echo: known answers and statistics (issue 2)."""
import numpy as np
import pytest

from rfstudy.sim import echo as E
from rfstudy.sim.array import beampattern, codebook_angles, dft_codebook, steering
from rfstudy.core.params import load


@pytest.mark.parametrize("n", [2, 16, 32])
def test_steering_unit_norm_and_phase_progression(n):
    theta = np.linspace(-1.4, 1.4, 29)
    a = steering(theta, n)
    assert a.shape == (29, n)
    np.testing.assert_allclose(np.linalg.norm(a, axis=-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(a), 1.0 / np.sqrt(n), atol=1e-12)
    ratio = a[:, 1:] / a[:, :-1]                       # e^{j pi sin theta} between neighbours
    np.testing.assert_allclose(ratio, np.exp(1j * np.pi * np.sin(theta))[:, None] * np.ones(n - 1), atol=1e-12)
    np.testing.assert_allclose(a[:, 0], 1.0 / np.sqrt(n))
    assert steering(np.zeros((2, 3)), n).shape == (2, 3, n)


@pytest.mark.parametrize("n", [8, 16, 32])
def test_codebook_orthonormal_and_rows_are_steering_vectors(n):
    C = dft_codebook(n)
    np.testing.assert_allclose(C @ C.conj().T, np.eye(n), atol=1e-12)
    np.testing.assert_allclose(np.sin(codebook_angles(n)), -1 + 2 * np.arange(n) / n, atol=1e-12)
    for k in (0, n // 3, n - 1):
        np.testing.assert_allclose(C[k], steering(codebook_angles(n)[k], n), atol=1e-12)
    # beam k has unit gain at its own angle and nulls at every other beam's angle
    G = beampattern(C, codebook_angles(n))
    np.testing.assert_allclose(G, np.eye(n), atol=1e-12)


def test_transmit_meets_power_budget():
    P = load("paper")
    rng = np.random.default_rng(0)
    beams = dft_codebook(32)[[3, 7, 10, 14, 18, 22, 25, 29]]
    powers = E.equal_powers(P)
    assert powers.sum() == pytest.approx(P.tx_power_w, rel=1e-12)       # sum_m P_m <= P_Tx, equality
    e = E.probing_symbols(8, 64, rng)
    np.testing.assert_allclose(np.abs(e), 1.0, atol=1e-12)              # unit-modulus QPSK
    X = E.transmit(beams, powers, e)
    assert X.shape == (32, 64)
    # orthonormal beams + unit-modulus symbols: ||s[n]||^2 = sum_m P_m in every slot
    np.testing.assert_allclose(np.sum(np.abs(X) ** 2, axis=0), powers.sum(), rtol=1e-10)
    # unequal powers, non-orthogonal beams: the mean per-slot power is sum P_m within its spread
    pw = rng.uniform(0, 1, 4); pw *= P.tx_power_w / pw.sum()
    V = steering(np.array([0.1, 0.12, -0.5, 0.7]), 32)
    Xs = E.transmit(V, pw, E.probing_symbols(4, 20000, rng))
    per_slot = np.sum(np.abs(Xs) ** 2, axis=0)
    assert abs(per_slot.mean() - pw.sum()) < 5 * per_slot.std() / np.sqrt(per_slot.size)
    with pytest.raises(ValueError):
        E.transmit(V, -pw, E.probing_symbols(4, 3, rng))
    with pytest.raises(ValueError):
        E.probing_symbols(2, 3, rng, kind="bpsk")


def test_echo_single_noiseless_scatterer_closed_form():
    rng = np.random.default_rng(1)
    nt, nr, n, ts = 8, 6, 10, 1e-3
    X = rng.standard_normal((nt, n)) + 1j * rng.standard_normal((nt, n))
    theta, beta, f = 0.3, 0.7 - 0.2j, 123.0
    R = E.echo(X, [theta], [beta], [f], n_rx=nr, slot_duration=ts, noise_power=0.0, rng=None)
    k, m, slot = np.arange(nr)[:, None], np.arange(nt), np.arange(n)[None, :]
    a_t_h_s = (np.exp(-1j * np.pi * m * np.sin(theta)) / np.sqrt(nt)) @ X      # a_t^H s[n]
    expected = beta * np.exp(2j * np.pi * f * slot * ts) * np.exp(1j * np.pi * k * np.sin(theta)) / np.sqrt(nr) * a_t_h_s
    np.testing.assert_allclose(R, expected, atol=1e-12)
    # superposition of two scatterers
    R2 = E.echo(X, [theta, -0.4], [beta, 0.1j], [f, -7.0], n_rx=nr, slot_duration=ts, noise_power=0.0, rng=None)
    Rb = E.echo(X, [-0.4], [0.1j], [-7.0], n_rx=nr, slot_duration=ts, noise_power=0.0, rng=None)
    np.testing.assert_allclose(R2, R + Rb, atol=1e-12)


def test_echo_noise_power_matches_within_its_spread():
    sigma2 = 1e-12
    R = E.echo(np.ones((4, 4000)), [], [], [], n_rx=32, slot_duration=1e-3, noise_power=sigma2,
               rng=np.random.default_rng(2))
    p = np.abs(R) ** 2                           # |z|^2 ~ Exp(sigma^2): std sigma^2
    assert abs(p.mean() - sigma2) < 5 * sigma2 / np.sqrt(p.size)
    # circular: E[z^2] = 0, independent real and imaginary parts of variance sigma^2/2 each
    assert abs(np.mean(R ** 2)) < 5 * sigma2 / np.sqrt(p.size)
    assert abs(np.mean(R.real ** 2) - sigma2 / 2) < 5 * sigma2 / np.sqrt(2 * p.size)
    with pytest.raises(ValueError):
        E.echo(np.ones((4, 4)), [0.0], [1.0], [0.0], n_rx=4, slot_duration=1e-3, noise_power=1.0, rng=None)


def test_nearest_beam_is_the_argmax_of_the_beam_gains():
    """array.nearest_beam (from sin(theta) alone) equals the argmax of |a_t^H v_k|^2 away from
    ties, for codebooks of N_s >= N_t / 2 beams, wrap-around at the end of the sector included."""
    from rfstudy.sim.array import codebook, nearest_beam

    rng = np.random.default_rng(4)
    for n_beams, n_ant in ((32, 32), (16, 16), (64, 32), (16, 32)):
        theta = rng.uniform(-np.pi / 2, np.pi / 2, 4000)
        gains = np.abs(steering(theta, n_ant).conj() @ codebook(n_beams, n_ant).T) ** 2
        top2 = np.sort(gains, axis=1)[:, -2:]
        clear = top2[:, 1] - top2[:, 0] > 1e-9 * top2[:, 1]          # no tie within rounding
        assert clear.mean() > 0.99
        np.testing.assert_array_equal(nearest_beam(theta, n_beams)[clear], gains.argmax(1)[clear])
    assert nearest_beam(np.arcsin(0.999), 32) == 0                 # sin = 1 wraps to beam 0 (sin = -1)
