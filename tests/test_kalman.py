"""The constant-velocity Kalman filter and the KF tracker (rfstudy.trackers.kalman)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from rfstudy.sim.array import dft_codebook
from rfstudy.sim.echo import echo, probing_symbols, transmit
from rfstudy.core.params import load
from rfstudy.trackers import make_tracker
from rfstudy.study import loop
from rfstudy.trackers.base import Observation, TargetState
from rfstudy.trackers.kalman import ConstantVelocityKF, KalmanTracker


def test_nees_is_chi_square_consistent():
    """Simulate the filter's own model for Q independent targets; the mean NEES over targets at a
    given block is chi2(4Q)/Q distributed: check it inside the two-sided 99.9 % interval."""
    rng = np.random.default_rng(0)
    Q, steps, dt = 400, 30, 0.064
    accel = (np.radians(10.0), 2.0)
    meas = (np.radians(2.0), 10.0)
    rate0 = (np.radians(60.0), 15.0)
    kf = ConstantVelocityKF(dt, accel)
    x = np.zeros((Q, 4))
    x[:, 0], x[:, 2] = rng.uniform(-1, 1, Q), rng.uniform(10, 50, Q)
    x[:, 1], x[:, 3] = rate0[0] * rng.standard_normal(Q), rate0[1] * rng.standard_normal(Q)
    g = np.array([dt ** 2 / 2, dt])                       # w = g * a, a ~ N(0, sigma_a^2)

    def measure(x):
        return np.stack([x[:, 0] + meas[0] * rng.standard_normal(Q), x[:, 2] + meas[1] * rng.standard_normal(Q)], 1)

    kf.initialise(measure(x), meas, rate0)
    lo, hi = chi2.ppf([0.0005, 0.9995], 4 * Q) / Q
    checked = []
    for k in range(1, steps + 1):
        x = x @ kf.F.T
        x[:, :2] += np.outer(accel[0] * rng.standard_normal(Q), g)
        x[:, 2:] += np.outer(accel[1] * rng.standard_normal(Q), g)
        kf.predict()
        kf.update(measure(x), meas)
        if k in (3, 15, 30):
            checked.append(kf.nees(x).mean())
    assert all(lo < m < hi for m in checked), (checked, lo, hi)
    # the covariance stays symmetric positive definite
    assert np.allclose(kf.P, kf.P.transpose(0, 2, 1)) and np.all(np.linalg.eigvalsh(kf.P) > 0)


def test_overconfident_filter_fails_the_nees_bound():
    """The same check catches a filter whose measurement noise is 10x too small (the test has power)."""
    rng = np.random.default_rng(1)
    Q, dt = 400, 0.064
    meas = (np.radians(2.0), 10.0)
    kf = ConstantVelocityKF(dt, (np.radians(10.0), 2.0))
    x = np.zeros((Q, 4))
    x[:, 0], x[:, 2] = rng.uniform(-1, 1, Q), rng.uniform(10, 50, Q)
    z = np.stack([x[:, 0] + meas[0] * rng.standard_normal(Q), x[:, 2] + meas[1] * rng.standard_normal(Q)], 1)
    kf.initialise(z, (meas[0] / 10, meas[1] / 10), (1e-3, 1e-3))
    assert kf.nees(x).mean() > chi2.ppf(0.9995, 4 * Q) / Q


# -- the tracker in the closed-loop order ----------------------------------------------------------
def _params(**over):
    return load("ci", **{"system.reflectivity_offset_db": 100.0, **over})


def _trajectory(P, n_blocks, manoeuvre_at):
    """Three CV targets in (theta, d); their rates change at block ``manoeuvre_at``."""
    T = P.system.n_slots * P.system.slot_duration_s
    # track order is not angle order: the sorted MUSIC estimates must be matched to the tracks
    th, d = np.radians([0.0, -30.0, 25.0]), np.array([30.0, 15.0, 40.0])
    dth, dd = np.radians([-5.0, 10.0, 8.0]), np.array([-1.0, 2.0, 0.5])
    out = []
    for l in range(n_blocks):
        out.append(TargetState(th.copy(), d.copy()))
        if l == manoeuvre_at:
            dth = dth + np.radians([15.0, -15.0, 10.0])
        th, d = th + dth * T, d + dd * T
    return out


def _observation(P, l, truth, training, rng):
    n = P.system.n_tx
    X = transmit(dft_codebook(n), np.full(n, P.tx_power_w / n), probing_symbols(n, P.system.n_slots, rng))
    gains = 10 ** (P.system.reflectivity_offset_db / 20) * (P.wavelength / (4 * np.pi * truth.distances)) ** 2
    R = echo(X, truth.angles, gains * np.exp(1j * rng.uniform(0, 2 * np.pi, 3)), np.zeros(3), n_rx=P.system.n_rx,
             slot_duration=P.system.slot_duration_s, noise_power=P.noise_power_w, rng=rng)
    return Observation(block=l, echo=R, transmit=X, beams=np.arange(n), powers=np.full(n, P.tx_power_w / n),
                       training=training, truth=truth if training else None)


def _run(P, n_blocks=50, n_train=20, seed=0, tracker=None):
    rng = np.random.default_rng(seed)
    traj = _trajectory(P, n_blocks + 1, manoeuvre_at=n_train + 2)
    tr = tracker or make_tracker("kf", P, 3, seed=seed)
    err = []
    for l in range(n_blocks):
        pred = loop.step(tr, _observation(P, l, traj[l], l < n_train, rng), traj[l + 1]).prediction.point()
        err.append(np.degrees(np.sqrt(np.sum((pred.angles - traj[l + 1].angles) ** 2))))
    return np.array(err), tr


def test_training_blocks_follow_the_truth_with_cv_rates():
    err, tr = _run(_params(), n_blocks=20, n_train=20)
    assert isinstance(tr, KalmanTracker) and tr.keeps_identity
    assert err[-1] < 0.05                       # CV extrapolation of exact truth: tiny error


def test_correct_mode_follows_a_manoeuvre_predict_mode_drifts():
    # measurement noise set to what MUSIC+LS achieves at this SNR (~0.01 deg, < 1 m)
    meas = {"kf.meas_std_angle_deg": 0.2, "kf.meas_std_distance_m": 1.0}
    err_c, _ = _run(_params(**{"kf.mode": "correct", **meas}))
    err_p, _ = _run(_params(**{"kf.mode": "predict", **meas}))
    assert np.array_equal(err_c[:20], err_p[:20])          # identical in training
    assert err_c[-10:].mean() < 0.3                         # MUSIC+LS corrections re-learn the rates
    assert err_p[-1] > 8.0 and err_p[-1] > 20 * err_c[-1]   # coasting on the old rates


def test_state_dict_round_trip_continues_bit_for_bit():
    P = _params()
    rng = np.random.default_rng(3)
    traj = _trajectory(P, 30, manoeuvre_at=12)
    a = make_tracker("kf", P, 3, seed=0)
    obs = [_observation(P, l, traj[l], l < 10, rng) for l in range(30)]
    for o in obs[:15]:
        a.observe(o)
    b = make_tracker("kf", P, 3, seed=0)
    b.load_state_dict(a.state_dict())
    for o in obs[15:]:
        a.observe(o)
        b.observe(o)
        pa, pb = a.predict(), b.predict()
        assert np.array_equal(pa.angles, pb.angles) and np.array_equal(pa.distances, pb.distances)


def test_prediction_before_any_observation_is_finite_and_in_range():
    P = load("ci")
    pred = make_tracker("kf", P, 3, seed=0).predict()
    assert pred.angles.shape == (1, 3) and np.all(np.abs(pred.angles) < P.sector_half_width)
    assert np.all((pred.distances >= P.system.r_min_m) & (pred.distances <= P.system.r_cell_m))


def test_the_filter_reflects_at_the_sector_edges_as_the_scene_does():
    """``reflect_states`` (cv.reflect_at_edges, stonesoup.reflect_at_edges) maps a predicted state
    beyond an edge of the annular sector where the scene's own reflection maps the target
    (rfstudy.sim.scene.Scene._reflect in Cartesian coordinates), and leaves states inside alone;
    its Jacobian is the map's, and the filter's covariance goes to J P J^T."""
    from types import SimpleNamespace

    from rfstudy.sim.scene import Scene
    from rfstudy.trackers.kalman import reflect_states

    hw, lo, hi = np.radians(60.0), 10.0, 50.0
    x = np.array([[hw + 0.03, 0.4, 30.0, -2.0],      # beyond the upper straight edge
                  [-hw - 0.02, -0.3, 25.0, 1.5],     # beyond the lower one
                  [0.2, 0.1, hi + 1.5, 3.0],         # beyond the far arc
                  [-0.4, -0.2, lo - 0.5, -4.0],      # inside r_min
                  [0.1, 0.05, 30.0, 1.0]])           # inside the sector
    xr, J = reflect_states(x, (-hw, hw, lo, hi))
    th, rate, d, drate = x.T
    e_r = np.stack([np.cos(th), np.sin(th)], 1)
    e_t = np.stack([-np.sin(th), np.cos(th)], 1)
    pos, vel = d[:, None] * e_r, drate[:, None] * e_r + (d * rate)[:, None] * e_t
    p2, v2 = Scene._reflect(SimpleNamespace(r_min=lo, r_max=hi, half_width=hw), pos, vel)
    th2, d2 = np.arctan2(p2[:, 1], p2[:, 0]), np.hypot(p2[:, 0], p2[:, 1])
    e_r2 = np.stack([np.cos(th2), np.sin(th2)], 1)
    e_t2 = np.stack([-np.sin(th2), np.cos(th2)], 1)
    scene = np.stack([th2, np.einsum("qi,qi->q", v2, e_t2) / d2, d2, np.einsum("qi,qi->q", v2, e_r2)], 1)
    assert np.allclose(xr, scene, atol=1e-12)
    assert np.array_equal(xr[4], x[4]) and np.array_equal(J[4], np.eye(4))
    step = 1e-7                                             # J is the map's Jacobian (central differences)
    for k in range(4):
        dx = np.zeros_like(x)
        dx[:, k] = step
        num = (reflect_states(x + dx, (-hw, hw, lo, hi))[0] - reflect_states(x - dx, (-hw, hw, lo, hi))[0]) / (2 * step)
        assert np.allclose(J[:, :, k], num, atol=1e-6)
    kf = ConstantVelocityKF(0.064, (np.radians(300.0), 5.0))
    kf.initialise(x[:, [0, 2]], (0.01, 1.0), (0.5, 5.0))
    kf.P[:, 0, 2] = kf.P[:, 2, 0] = 0.003                   # a correlation the reflection must negate
    kf.x = x.copy()
    plain = (kf.x @ kf.F.T, kf.F @ kf.P @ kf.F.T + kf.Qw)
    kf.bounds = (-hw, hw, lo, hi)
    x_pred, P_pred = kf.predicted()
    xr2, J2 = reflect_states(plain[0], kf.bounds)
    assert np.array_equal(x_pred, xr2)
    assert np.allclose(P_pred, J2 @ plain[1] @ np.swapaxes(J2, 1, 2))


def test_straight_motion_is_the_cartesian_line_and_its_jacobian():
    """cv.motion straight: the polar state moved on the straight line of its Cartesian velocity, to
    first order the polar model plus the centripetal d theta_dot^2 T and the Coriolis -2 d_dot
    theta_dot T / d; its Jacobian is the map's (central differences)."""
    from rfstudy.trackers.kalman import straight_motion

    rng = np.random.default_rng(0)
    x = np.column_stack([rng.uniform(-1, 1, 20), rng.uniform(-1, 1, 20), rng.uniform(10, 50, 20), rng.uniform(-15, 15, 20)])
    T = 0.064
    y, J = straight_motion(x, T)
    th, w, d, r = x.T
    u, n = np.column_stack([np.cos(th), np.sin(th)]), np.column_stack([-np.sin(th), np.cos(th)])
    p = d[:, None] * u + (r[:, None] * u + (d * w)[:, None] * n) * T
    np.testing.assert_allclose(y[:, 2], np.linalg.norm(p, axis=1), rtol=1e-12)
    np.testing.assert_allclose(y[:, 0], np.arctan2(p[:, 1], p[:, 0]), atol=1e-12)
    eps = 1e-6
    for k in range(4):
        e = np.zeros(4)
        e[k] = eps
        np.testing.assert_allclose(J[:, :, k], (straight_motion(x + e, T)[0] - straight_motion(x - e, T)[0]) / (2 * eps),
                                   atol=1e-6)
    small, _ = straight_motion(x, 1e-5)
    np.testing.assert_allclose((small[:, 3] - r) / 1e-5, d * w ** 2, rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose((small[:, 1] - w) / 1e-5, -2 * r * w / d, rtol=1e-3, atol=1e-3)
    with pytest.raises(ValueError, match="unknown motion"):
        ConstantVelocityKF(T, (1.0, 1.0), motion="curvy")


def test_straight_motion_predicts_the_scenes_targets_better_than_the_polar_model():
    """One block of the quick scene (its accelerations and turns included), from each target's true
    state: straight motion then the edge reflection predicts the next true state with less than
    half the polar model's median range-rate and angular-rate error."""
    from rfstudy.sim.scene import Scene
    from rfstudy.trackers.kalman import reflect_states, sector_bounds, straight_motion

    P = load("quick")
    sc = Scene(P, 9, seed=101)
    T, b = sc.block_duration, sector_bounds(P)
    kf = ConstantVelocityKF(T, (1.0, 1.0))

    def state():
        p, v = sc._pos, sc._vel
        d = np.hypot(p[:, 0], p[:, 1])
        return np.column_stack([np.arctan2(p[:, 1], p[:, 0]), (p[:, 0] * v[:, 1] - p[:, 1] * v[:, 0]) / d ** 2, d,
                                (p * v).sum(1) / d])
    err = {"straight": [], "polar": []}
    for _ in range(200):
        x0 = state()
        sc.advance()
        x1 = state()
        err["straight"].append(np.abs(reflect_states(straight_motion(x0, T)[0], b)[0] - x1))
        err["polar"].append(np.abs(reflect_states(x0 @ kf.F.T, b)[0] - x1))
    med = {k: np.median(np.array(v), axis=(0, 1)) for k, v in err.items()}
    assert med["straight"][3] < 0.5 * med["polar"][3] and med["straight"][1] < 0.5 * med["polar"][1]
