"""Cramér-Rao bounds (rfstudy.estimators.bounds): closed form, dense brute force, ordering, and MUSIC/ESPRIT
Monte Carlo against the receive-only bound."""
import numpy as np
import pytest

from rfstudy.estimators import bounds, doa
from rfstudy.sim.array import steering
from rfstudy.sim.echo import echo

TS = 1e-3


def _random_x(rng, n_tx, n_slots):
    return (rng.standard_normal((n_tx, n_slots)) + 1j * rng.standard_normal((n_tx, n_slots))) / np.sqrt(2 * n_tx)


def _dense_fisher_inverse(J, C):
    """diag of (2 Re J^H C^-1 J)^-1 for a dense real-parameter Jacobian J (complex rows)."""
    F = 2.0 * np.real(J.conj().T @ np.linalg.solve(C, J))
    return np.diag(np.linalg.inv(F))


def _mu(X, th, beta, f, n_rx):
    return echo(X, th, beta, f, n_rx=n_rx, slot_duration=TS, noise_power=0.0, rng=None).ravel(order="F")


def _dense_cov(X, c_ang, c_pow, c_dop, n_rx, sigma2):
    n = n_rx * X.shape[1]
    C = sigma2 * np.eye(n, dtype=complex)
    for ang, pw, dop in zip(c_ang, c_pow, c_dop):
        g = _mu(X, [ang], [1.0], [dop], n_rx)
        C += pw * np.outer(g, g.conj())
    return C


@pytest.fixture
def small_case():
    rng = np.random.default_rng(7)
    n_tx, n_rx, n_slots = 5, 6, 7
    X = _random_x(rng, n_tx, n_slots)
    th = np.array([-0.4, 0.3])
    beta = np.array([1.2 * np.exp(0.3j), 0.7 * np.exp(-1.1j)])
    f = np.array([13.0, -40.0])
    clutter = (np.array([-0.9, 0.05, 0.6]), np.array([3.0, 10.0, 0.5]), np.array([2.0, -1.0, 4.0]))
    return dict(X=X, th=th, beta=beta, f=f, n_rx=n_rx, sigma2=0.3, clutter=clutter)


@pytest.mark.parametrize("with_clutter", [False, True])
def test_full_crb_matches_dense_finite_differences(small_case, with_clutter):
    c = small_case
    X, th, beta, f, n_rx, s2 = c["X"], c["th"], c["beta"], c["f"], c["n_rx"], c["sigma2"]
    clutter = c["clutter"] if with_clutter else None
    C = _dense_cov(X, *clutter, n_rx, s2) if with_clutter else s2 * np.eye(n_rx * X.shape[1])
    # real parameters [theta (Q), f (Q), Re beta (Q), Im beta (Q)], central differences of the echo model
    eta = np.concatenate([th, f, beta.real, beta.imag])
    Q = th.size

    def mu(e):
        return _mu(X, e[:Q], e[2 * Q:3 * Q] + 1j * e[3 * Q:], e[Q:2 * Q], n_rx)

    steps = np.concatenate([np.full(Q, 1e-6), np.full(Q, 1e-3), np.full(2 * Q, 1e-6)])
    J = np.stack([(mu(eta + h * e) - mu(eta - h * e)) / (2 * h) for h, e in zip(steps, np.eye(eta.size))], 1)
    want = _dense_fisher_inverse(J, C)[:Q]
    got = bounds.full_crb(X, th, beta, f, n_rx=n_rx, slot_duration=TS, noise_power=s2, clutter=clutter)
    np.testing.assert_allclose(got, want, rtol=1e-5)


@pytest.mark.parametrize("with_clutter", [False, True])
def test_receive_only_crb_matches_dense_deterministic_model(small_case, with_clutter):
    c = small_case
    X, th, beta, f, n_rx, s2 = c["X"], c["th"], c["beta"], c["f"], c["n_rx"], c["sigma2"]
    clutter = c["clutter"] if with_clutter else None
    n_slots, Q = X.shape[1], th.size
    C = _dense_cov(X, *clutter, n_rx, s2) if with_clutter else s2 * np.eye(n_rx * n_slots)
    # the true per-slot waveforms x_q[n]: the echo of each target alone, read through a_r
    t = np.arange(n_slots) * TS
    x = beta[:, None] * np.exp(2j * np.pi * f[:, None] * t) * (steering(th, X.shape[0]).conj() @ X)   # (Q, N)
    a = steering(th, n_rx)
    da = 1j * np.pi * np.cos(th)[:, None] * np.arange(n_rx) * a
    cols = [np.kron(x[q], da[q]) for q in range(Q)]                       # d mu / d theta_q
    for n in range(n_slots):                                              # Re and Im of every x_q[n]
        for q in range(Q):
            e = np.zeros(n_slots)
            e[n] = 1.0
            cols += [np.kron(e, a[q]), 1j * np.kron(e, a[q])]
    want = _dense_fisher_inverse(np.stack(cols, 1), C)[:Q]
    got = bounds.receive_only_crb(X, th, beta, f, n_rx=n_rx, slot_duration=TS, noise_power=s2, clutter=clutter)
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_single_source_closed_form_and_batch():
    rng = np.random.default_rng(3)
    n_tx, n_rx, n_slots = 8, 12, 20
    X = _random_x(rng, n_tx, n_slots)
    th, beta, f = 0.35, 0.8 - 0.2j, 25.0
    x = beta * (steering(th, n_tx).conj() @ X)
    want = bounds.single_source_crb(n_rx, th, float(np.sum(np.abs(x) ** 2)), 0.5)
    got = bounds.receive_only_crb(X, [th], [beta], [f], n_rx=n_rx, slot_duration=TS, noise_power=0.5)
    np.testing.assert_allclose(got, [want], rtol=1e-10)
    # a batch of blocks gives the per-block answers
    Xb = np.stack([X, _random_x(rng, n_tx, n_slots)])
    thb = np.array([[th, -0.5], [0.1, 0.7]])
    gb = np.array([[beta, 0.3], [1.0, 2.0j]])
    fb = np.array([[f, 0.0], [-3.0, 9.0]])
    for fn in (bounds.receive_only_crb, bounds.full_crb):
        kw = dict(n_rx=n_rx, slot_duration=TS, noise_power=0.5)
        batch = fn(Xb, thb, gb, fb, **kw)
        for b in range(2):
            np.testing.assert_allclose(batch[b], fn(Xb[b], thb[b], gb[b], fb[b], **kw), rtol=1e-10)


def test_full_never_above_receive_only_and_clutter_never_helps():
    rng = np.random.default_rng(11)
    n_tx, n_rx, n_slots, Q, P = 8, 8, 16, 3, 12
    kw = dict(n_rx=n_rx, slot_duration=TS, noise_power=1.0)
    for _ in range(10):
        X = _random_x(rng, n_tx, n_slots) if rng.random() < 0.5 else \
            steering(rng.uniform(-1, 1, 2), n_tx).T @ (rng.standard_normal((2, n_slots)) + 0j)   # rank-2 beams
        th = rng.uniform(-1.0, 1.0, Q)
        g = 10 ** rng.uniform(-1, 1.5, Q) * np.exp(2j * np.pi * rng.random(Q))
        f = rng.normal(0, 30, Q)
        clutter = (rng.uniform(-1, 1, P), 10 ** rng.uniform(0, 3, P), rng.normal(0, 5, P))
        rx, full = bounds.receive_only_crb(X, th, g, f, **kw), bounds.full_crb(X, th, g, f, **kw)
        rxc = bounds.receive_only_crb(X, th, g, f, clutter=clutter, **kw)
        fullc = bounds.full_crb(X, th, g, f, clutter=clutter, **kw)
        assert np.all(full <= rx * (1 + 1e-8)) and np.all(fullc <= rxc * (1 + 1e-8))
        assert np.all(rxc >= rx * (1 - 1e-8)) and np.all(fullc >= full * (1 - 1e-8))


def test_white_noise_bounds_scale_with_snr():
    """Without clutter both bounds are inversely proportional to |beta|^2 / sigma^2."""
    rng = np.random.default_rng(9)
    X = _random_x(rng, 6, 12)
    th, g, f = np.array([0.1, -0.6]), np.array([1.0 + 1j, 0.4]), np.array([5.0, -7.0])
    kw = dict(n_rx=7, slot_duration=TS, noise_power=2.0)
    for fn in (bounds.receive_only_crb, bounds.full_crb):
        np.testing.assert_allclose(fn(X, th, 1e5 * g, f, **kw), 1e-10 * fn(X, th, g, f, **kw), rtol=1e-8)


def test_unlit_target_has_infinite_bound_and_root_sum():
    rng = np.random.default_rng(5)
    X = _random_x(rng, 6, 10)
    crb = bounds.full_crb(X, [0.2, -0.3], [1.0, 0.0], [0.0, 0.0], n_rx=6, slot_duration=TS, noise_power=1.0)
    assert np.isfinite(crb[0]) and np.isinf(crb[1])
    np.testing.assert_allclose(bounds.root_sum_deg(np.array([1e-4, 4e-4, np.inf]), [True, True, False]),
                               np.degrees(np.sqrt(5e-4)))
    assert np.isnan(bounds.root_sum_deg(np.array([1.0]), [False]))


def test_music_variance_reaches_receive_only_bound():
    """One target at 20 dB per antenna and slot, 16 x 16 antennas, 64 slots, random full-rank
    probing: MUSIC's Monte Carlo variance against the receive-only CRB (an independent
    implementation measured 1.02x; ESPRIT 3.0x; the full CRB 2.2x below). The tolerance is four
    standard errors of a variance ratio estimated from T trials, sqrt(2/T) relative."""
    rng = np.random.default_rng(2026)
    n_tx = n_rx = 16
    n_slots, trials, sigma2 = 64, 400, 1.0
    th = np.radians(17.0)
    err_m, err_e, crb_rx, crb_full = [], [], [], []
    for _ in range(trials):
        X = _random_x(rng, n_tx, n_slots) * np.sqrt(n_tx)      # E|a_t^H s[n]|^2 = 1
        beta = np.sqrt(100.0 * n_rx * sigma2) * np.exp(2j * np.pi * rng.random())   # 20 dB per antenna and slot
        f = rng.normal(0.0, 20.0)
        R = echo(X, [th], [beta], [f], n_rx=n_rx, slot_duration=TS, noise_power=sigma2, rng=rng)
        err_m.append(doa.music(R, 1, grid=1024)[0] - th)
        err_e.append(doa.esprit(R, 1)[0] - th)
        kw = dict(n_rx=n_rx, slot_duration=TS, noise_power=sigma2)
        crb_rx.append(bounds.receive_only_crb(X, [th], [beta], [f], **kw)[0])
        crb_full.append(bounds.full_crb(X, [th], [beta], [f], **kw)[0])
    ratio_music = np.mean(np.square(err_m)) / np.mean(crb_rx)
    tol = 4.0 * np.sqrt(2.0 / trials)
    assert abs(ratio_music - 1.0) < tol, ratio_music
    ratio_esprit = np.mean(np.square(err_e)) / np.mean(crb_rx)
    assert ratio_esprit > 1.0 + tol, ratio_esprit          # ESPRIT is not efficient (about 3x)
    gain = np.mean(crb_rx) / np.mean(crb_full)
    assert 1.5 < gain < 3.0, gain                          # the transmit aperture's information (about 2.2x)


def test_the_bound_with_the_clutter_estimated_is_the_bound_of_a_clutter_that_fills_its_model():
    """fitted_clutter_crb(terms=1): the clutter an unknown static Toeplitz channel. 63 zero-Doppler
    patches at distinct sin(angle) span exactly that channel's space, so the full bound with them
    as known-covariance interference of a power far above the noise (which then removes their span)
    is the same bound; more slow terms take more information, never less than noise alone; a
    target without Doppler is itself a static channel and keeps no angle information."""
    rng = np.random.default_rng(0)
    X = (rng.standard_normal((32, 64)) + 1j * rng.standard_normal((32, 64))) / np.sqrt(2)
    ang, g, dop = np.radians([-30.0, 5.0, 40.0]), np.array([1.0, 0.5j, 0.3]), np.array([150.0, -220.0, 80.0])
    kw = dict(n_rx=32, slot_duration=1e-3, noise_power=1e-2)
    u = -1 + 2 * (np.arange(63) + 0.5) / 63
    known = bounds.full_crb(X, ang, g, dop, clutter=(np.arcsin(u), np.full(63, 1e8), np.zeros(63)), **kw)
    f1 = bounds.fitted_clutter_crb(X, ang, g, dop, terms=1, **kw)
    np.testing.assert_allclose(f1, known, rtol=1e-8)
    f3 = bounds.fitted_clutter_crb(X, ang, g, dop, terms=3, **kw)
    white = bounds.full_crb(X, ang, g, dop, **kw)
    assert (white < f1).all() and (f1 < f3).all()
    still = bounds.fitted_clutter_crb(X, ang, g, np.array([150.0, 0.0, 80.0]), terms=1, **kw)
    assert still[1] > 1e6 * f1[1] and np.allclose(still[[0, 2]], f1[[0, 2]], rtol=1e-3)
    # batched over blocks: the same as one block at a time
    Xb, ab = np.stack([X, X[:, ::-1]]), np.stack([ang, ang[::-1]])
    both = bounds.fitted_clutter_crb(Xb, ab, g, dop, terms=2, **kw)
    for b in range(2):
        np.testing.assert_allclose(both[b], bounds.fitted_clutter_crb(Xb[b], ab[b], g, dop, terms=2, **kw), rtol=1e-12)
