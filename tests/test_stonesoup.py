"""Stone Soup detect-then-track baselines (rfstudy.trackers.stonesoup) and the gated KF.

GOSPA cross-checked against Stone Soup's own GOSPAMetric; a noiseless two-target crossing scene
(identities kept, a far-off false detection gated out, a dead track's output handed over); exact
resume from a checkpoint and across processes; the KF's gate.
"""
from __future__ import annotations

import io
import subprocess
import sys
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pandas.testing as pdt
import pytest
import torch

from rfstudy.estimators import metrics
from rfstudy.core.params import ParamsError, load
from rfstudy.study.runner import ClosedLoop
from rfstudy.trackers import make_tracker
from rfstudy.trackers.base import Observation, TargetState

WORKER = Path(__file__).resolve().parent / "store_worker.py"
REPO = WORKER.parent.parent


def numbers(table: pd.DataFrame) -> pd.DataFrame:
    return table.drop(columns=[c for c in table.columns if c.startswith("time_")])


# -- GOSPA against Stone Soup ---------------------------------------------------------------------
def _stonesoup_gospa(ta, td, ea, ed, *, c, p, eta):
    """Stone Soup's GOSPAMetric (alpha = 2) on the states (theta_deg, sqrt(eta_deg) d), whose
    Euclidean distance is rfstudy's base distance sqrt(dtheta_deg^2 + eta (180/pi)^2 dd^2)."""
    from stonesoup.measures import Euclidean
    from stonesoup.metricgenerator.ospametric import GOSPAMetric
    from stonesoup.types.state import State

    ts = datetime(2000, 1, 1)
    w = np.sqrt(eta) * metrics.DEG

    def states(a, d):
        return [State(np.array([[np.degrees(x)], [w * y]]), timestamp=ts) for x, y in zip(a, d)]
    g = GOSPAMetric(c=c, p=p, measure=Euclidean())
    m, _ = g.compute_gospa_metric(states(ea, ed), states(ta, td))
    return m.value


@pytest.mark.parametrize("n_true,n_est", [(1, 1), (3, 3), (4, 2), (2, 5), (6, 6), (0, 3), (3, 0), (9, 7)])
def test_gospa_equals_stonesoups_gospametric(n_true, n_est):
    rng = np.random.default_rng([9, n_true, n_est])
    c, p, eta = 10.0, 2.0, 1e-3
    for trial in range(6):
        ta, td = rng.uniform(-1.0, 1.0, n_true), rng.uniform(10, 50, n_true)
        # estimates: some near a target (localised), the rest anywhere (false tracks / misses)
        ea, ed = rng.uniform(-1.0, 1.0, n_est), rng.uniform(10, 50, n_est)
        k = min(n_true, n_est, trial)
        ea[:k] = ta[:k] + rng.normal(0, np.radians(3), k)
        ed[:k] = td[:k] + rng.normal(0, 2, k)
        # pad both sides with NaN (absent) to one common width, as rfstudy allows
        width = max(n_true, n_est, 1) + 1
        pad = lambda x: np.concatenate([x, np.full(width - len(x), np.nan)])
        ours = metrics.gospa(pad(ta), pad(ea), pad(td), pad(ed), c=c, p=p, eta=eta)
        ref = _stonesoup_gospa(ta, td, ea, ed, c=c, p=p, eta=eta)
        # Stone Soup reports the parts as sums of p-th powers, rfstudy as their p-th roots
        assert ours.total[0] == pytest.approx(ref["distance"], rel=1e-12, abs=1e-12)
        assert ours.localisation[0] ** p == pytest.approx(ref["localisation"], rel=1e-10, abs=1e-10)
        assert ours.missed[0] ** p == pytest.approx(ref["missed"], rel=1e-12, abs=1e-12)
        assert ours.false[0] ** p == pytest.approx(ref["false"], rel=1e-12, abs=1e-12)


# -- the crossing scene -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ci():
    return load("ci")


def _crossing(n_blocks: int, dt: float):
    """Two targets crossing in angle (-20 deg -> +20 deg and back) at 25 m and 31 m, constant rates."""
    t = np.arange(n_blocks) * dt
    rate = np.radians(40.0) / (n_blocks * dt)
    ang = np.stack([np.radians(-20) + rate * t, np.radians(20) - rate * t], axis=1)
    dist = np.stack([25.0 + 0.0 * t, 31.0 + 0.0 * t], axis=1)
    return ang, dist


def _train(tracker, ang, dist, n_train, params):
    s = params.system
    z = np.zeros((s.n_rx, s.n_slots), complex)
    x = np.zeros((s.n_tx, s.n_slots), complex)
    for l in range(n_train):
        tracker.observe(Observation(block=l, echo=z, transmit=x, beams=np.zeros(1, int), powers=np.ones(1),
                                    training=True, truth=TargetState(ang[l], dist[l])))


def _sorted_detections(ang, dist):
    order = np.argsort(ang)                     # estimator order: by angle, no identity
    return np.stack([ang[order], dist[order]], axis=1)


def test_gnn_keeps_both_identities_through_a_crossing(ci):
    n, n_train = 60, 10
    dt = ci.system.n_slots * ci.system.slot_duration_s
    ang, dist = _crossing(n, dt)
    tr = make_tracker("stonesoup_gnn", ci, 2, seed=0)
    _train(tr, ang, dist, n_train, ci)
    swapped_detections = False
    for l in range(n_train, n - 1):
        z = _sorted_detections(ang[l], dist[l])
        swapped_detections |= bool(z[0, 1] != dist[l, 0])
        tr.update_with_detections(l, z)
        pred = tr.predict()
        assert tr.diagnostics()["ss_associated"] == 2
        err = np.degrees(np.abs(pred.angles[0] - ang[l + 1]))
        assert err.max() < 0.5, (l, err)                              # output q is target q
        assert np.abs(pred.distances[0] - dist[l + 1]).max() < 0.5
    assert swapped_detections                                          # the crossing happened
    assert tr.diagnostics()["ss_tracks"] == 2 and tr.diagnostics()["ss_owned"] == 2


@pytest.mark.parametrize("gate_prob,rejected", [(0.99, True), (1.0, False)])
def test_gate_rejects_a_far_off_false_detection(ci, gate_prob, rejected):
    n, n_train, bad = 40, 10, 20
    dt = ci.system.n_slots * ci.system.slot_duration_s
    ang, dist = _crossing(n, dt)
    p = load("ci", **{"stonesoup.gate_prob": gate_prob})
    tr = make_tracker("stonesoup_gnn", p, 2, seed=0)
    _train(tr, ang, dist, n_train, p)
    for l in range(n_train, bad + 1):
        z = np.stack([ang[l], dist[l]], axis=1)
        if l == bad:   # target 0's detection replaced by a false one 30 deg and 20 m away
            z[0] = [ang[l, 0] + np.radians(30), dist[l, 0] + 20]
        tr.update_with_detections(l, z)
    pred = tr.predict()
    err0 = np.degrees(abs(pred.angles[0, 0] - ang[bad + 1, 0]))
    if rejected:
        assert tr.diagnostics()["ss_associated"] == 1                  # only target 1's detection used
        assert err0 < 0.01                                             # target 0 coasted on its track
    else:
        assert tr.diagnostics()["ss_associated"] == 2
        assert pred.angles[0, 0] - ang[bad + 1, 0] > np.radians(0.3)   # pulled to the false detection
    assert np.degrees(abs(pred.angles[0, 1] - ang[bad + 1, 1])) < 0.5


@pytest.mark.parametrize("max_step,rejected", [(2.0, True), (0.0, False), (5.0, False)])
def test_the_largest_step_rejects_a_detection_the_mahalanobis_gate_takes(ci, max_step, rejected):
    """stonesoup.max_step_deg: a false detection 3 deg from target 0 (inside the chi2 gate of a
    wide P_G) is not a hypothesis of its track when the largest step is 2 deg; 0 = no limit."""
    n, n_train, bad = 40, 10, 20
    dt = ci.system.n_slots * ci.system.slot_duration_s
    ang, dist = _crossing(n, dt)
    p = load("ci", **{"stonesoup.gate_prob": 1.0 - 1e-9, "stonesoup.max_step_deg": max_step})
    tr = make_tracker("stonesoup_gnn", p, 2, seed=0)
    _train(tr, ang, dist, n_train, p)
    for l in range(n_train, bad + 1):
        z = np.stack([ang[l], dist[l]], axis=1)
        if l == bad:
            z[0] = [ang[l, 0] + np.radians(3.0), dist[l, 0]]
        tr.update_with_detections(l, z)
    assert tr.diagnostics()["ss_associated"] == (1 if rejected else 2)


@pytest.mark.parametrize("method", ["stonesoup_gnn", "stonesoup_jpda"])
def test_a_dead_track_holds_its_last_prediction_then_adopts_a_new_track(ci, method):
    n_train = 10
    dt = ci.system.n_slots * ci.system.slot_duration_s
    ang, dist = _crossing(60, dt)
    ss = ci.stonesoup
    tr = make_tracker(method, ci, 2, seed=0)
    _train(tr, ang, dist, n_train, ci)
    l = n_train
    # target 0 vanishes from the detections until its track is deleted
    while tr.diagnostics().get("ss_owned", 2) == 2:
        tr.update_with_detections(l, np.stack([ang[l, 1:], dist[l, 1:]], axis=1))
        l += 1
        assert l < n_train + ss.delete_misses + 2
    assert l - n_train == ss.delete_misses
    held = tr.predict().angles[0, 0]
    died = l
    # still no detection of target 0: its output holds, target 1 is tracked
    for _ in range(2):
        tr.update_with_detections(l, np.stack([ang[l, 1:], dist[l, 1:]], axis=1))
        assert tr.predict().angles[0, 0] == held
        l += 1
    # target 0 reappears 10 deg away from the held value: a new track is confirmed M-of-N and adopted
    new_ang = held + np.radians(10)
    for k in range(ss.confirm_m):
        tr.update_with_detections(l, np.array([[new_ang, 40.0], [ang[l, 1], dist[l, 1]]]))
        l += 1
        if k < ss.confirm_m - 1:
            assert tr.diagnostics()["ss_owned"] == 1
    assert tr.diagnostics()["ss_owned"] == 2 and l > died
    pred = tr.predict()
    assert abs(np.degrees(pred.angles[0, 0] - new_ang)) < 1.0 and abs(pred.distances[0, 0] - 40.0) < 1.0
    assert np.degrees(abs(pred.angles[0, 1] - ang[l, 1])) < 0.5


def test_duplicate_tracks_deletes_one_of_each_agreeing_pair():
    from rfstudy.trackers.stonesoup import duplicate_tracks

    n = 3
    base = np.array([[0.10, 30.0]] * n)
    x = np.stack([base, base + [0.01, 0.05], base + [0.5, 0.0], base + [0.5, 0.1], base + [0.5, 0.05]])
    P = np.broadcast_to(0.01 * np.eye(2), (5, n, 2, 2)).copy()
    P[1] *= 2.0                                  # track 1 is the less certain of the pair (0, 1)
    x[4, 1] += [3.0, 0.0]                        # track 4 agrees with 2 and 3 but in one block
    gate = 1.386                                 # chi2_2 at 0.5
    assert duplicate_tracks(x, P, np.zeros(5, bool), gate) == [1, 3]
    # of a pair, the one no output owns goes, however certain it is
    assert duplicate_tracks(x, P, np.array([False, True, True, False, False]), gate) == [0, 3]
    # of two owned tracks one goes only while an unowned track is left for its output to adopt
    assert duplicate_tracks(x, P, np.array([True, True, True, True, False]), gate) == [1]
    assert duplicate_tracks(x, P, np.ones(5, bool), gate) == []
    # a pair apart in one of the n blocks is kept
    x[3, 0] += [3.0, 0.0]
    assert duplicate_tracks(x, P, np.zeros(5, bool), gate) == [1]
    assert duplicate_tracks(x[:1], P[:1], np.zeros(1, bool), gate) == []


@pytest.mark.parametrize("blocks", [0, 3])
def test_a_coalesced_jpda_track_is_deleted_and_its_output_adopts_the_target_again(blocks):
    """JPDA's coalescence: target 0 (2 deg from target 1) goes undetected, its track is pulled onto
    target 1's detection and, updated by it every block, is never deleted by time: output 0 stays on
    target 1 when target 0 reappears 28 deg away. With stonesoup.duplicate_blocks both tracks stay
    while no other track is there (two close targets keep their tracks), and once target 0's new
    track is confirmed one duplicate goes and its output adopts the new track."""
    p = load("ci", **{"stonesoup.duplicate_blocks": blocks})
    dt = p.system.n_slots * p.system.slot_duration_s
    n_train, back = 10, 30
    ang = np.tile(np.radians([8.0, 10.0]), (40, 1))
    dist = np.full((40, 2), 30.0)
    tr = make_tracker("stonesoup_jpda", p, 2, seed=0)
    _train(tr, ang, dist, n_train, p)
    for l in range(n_train, back + 6):
        z = np.array([[ang[l, 1], dist[l, 1]]])
        if l >= back:
            z = np.array([[np.radians(-20.0), 40.0], [ang[l, 1], dist[l, 1]]])
        tr.update_with_detections(l, z)
    pred = tr.predict()
    assert np.degrees(abs(pred.angles[0, 1] - ang[0, 1])) < 0.1
    if blocks:
        assert abs(np.degrees(pred.angles[0, 0]) + 20.0) < 0.5 and tr.diagnostics()["ss_tracks"] == 2
    else:
        assert abs(np.degrees(pred.angles[0, 0]) - 10.0) < 0.5 and tr.diagnostics()["ss_tracks"] == 3


# -- resume and determinism -------------------------------------------------------------------------
@pytest.mark.parametrize("method,over", [
    ("stonesoup_gnn", {}), ("stonesoup_jpda", {}), ("stonesoup_jpda", {"stonesoup.duplicate_blocks": 2}),
    ("stonesoup_gnn", {"stonesoup.calibration_blocks": 4}), ("stonesoup_jpda", {"stonesoup.calibration_blocks": 4}),
    ("stonesoup_gnn", {"stonesoup.coordinates": "cartesian", "stonesoup.detector": "esprit",
                       "stonesoup.reflect_at_edges": False}),
])
def test_checkpoint_in_inference_resumes_bit_for_bit(method, over):
    p = load("ci", **over)
    full = ClosedLoop(p, method, 3, 0).run()
    first = ClosedLoop(p, method, 3, 0)
    first.run(p.system.n_train_blocks + 6)             # past initiations and deletions
    buf = io.BytesIO()
    torch.save(first.state_dict(), buf)
    buf.seek(0)
    second = ClosedLoop(p, method, 3, 0)
    second.load_state_dict(torch.load(buf, weights_only=True))
    pdt.assert_frame_equal(numbers(second.run()), numbers(full), check_exact=True)
    inf = full[full["phase"] == "inference"]
    assert (inf["diag_ss_associated"] > 0).any()


def test_a_fresh_process_gives_the_same_numbers(tmp_path):
    """Stone Soup hashes tracks and detections by object id; the ordered sets keep runs equal."""
    p = load("ci")
    ref = ClosedLoop(p, "stonesoup_jpda", 3, 0).run()
    done = subprocess.run([sys.executable, str(WORKER), str(tmp_path), "stonesoup_jpda", "--profile", "ci",
                           "--q", "3", "--seed", "0"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    (res,) = list((tmp_path / "runs").glob("*/result.parquet"))
    pdt.assert_frame_equal(numbers(pd.read_parquet(res)), numbers(ref), check_exact=True)


def test_jpda_above_its_q_limit_associates_by_gnn_and_says_so():
    p = load("ci", **{"stonesoup.jpda_max_q": 2})
    t = ClosedLoop(p, "stonesoup_jpda", 3, 0).run()
    g = ClosedLoop(p, "stonesoup_gnn", 3, 0).run()
    assert (t["diag_ss_jpda"] == 0).all()
    cols = [c for c in t.columns if c.startswith("rsse_") or c.startswith("gospa")]
    pdt.assert_frame_equal(t[cols], g[cols], check_exact=True)
    assert (ClosedLoop(load("ci"), "stonesoup_jpda", 3, 0).run()["diag_ss_jpda"] == 1).all()


# -- parameters and the gated KF --------------------------------------------------------------------
@pytest.mark.parametrize("key,value", [("stonesoup.detector", "capon"), ("stonesoup.gate_prob", 0.0),
                                       ("stonesoup.confirm_m", 4), ("kf.gate_prob", 1.0),
                                       ("stonesoup.duplicate_blocks", -1), ("stonesoup.duplicate_gate_prob", 1.0),
                                       ("run.extra_methods", ["nope"])])
def test_bad_parameters_name_the_key(key, value):
    with pytest.raises(ParamsError, match=key.replace(".", r"\.")):
        load("ci", **{key: value})


def test_kf_gate_only_changes_inference_and_default_is_off():
    base = ClosedLoop(load("ci"), "kf", 3, 0).run()
    assert load("paper").kf.gate_prob == 0
    gated = ClosedLoop(load("ci", **{"kf.gate_prob": 0.5}), "kf", 3, 0).run()
    tr = base["phase"] == "training"
    cols = ["rsse_angle_deg", "rsse_distance_m", "gospa"]
    pdt.assert_frame_equal(numbers(gated[tr]), numbers(base[tr]), check_exact=True)
    assert not np.array_equal(gated.loc[~tr, cols].to_numpy(), base.loc[~tr, cols].to_numpy())


def test_kf_innovation_distance_matches_the_formula():
    from rfstudy.trackers.kalman import ConstantVelocityKF

    kf = ConstantVelocityKF(0.064, (0.5, 5.0))
    kf.initialise(np.array([[0.1, 20.0], [-0.3, 40.0]]), (0.05, 3.0), (1.0, 10.0))
    kf.predict()
    z = np.array([[0.2, 25.0], [-0.3, 40.0]])
    nis = kf.innovation_nis(z, (0.05, 3.0))
    for q in range(2):
        H = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
        S = H @ kf.P[q] @ H.T + np.diag([0.05 ** 2, 9.0])
        v = z[q] - H @ kf.x[q]
        assert nis[q] == pytest.approx(v @ np.linalg.solve(S, v), rel=1e-12)
    assert nis[1] == 0.0


def test_the_reflecting_transition_predicts_the_reflected_state():
    """``stonesoup.reflect_at_edges``: Stone Soup's ExtendedKalmanPredictor on
    :func:`rfstudy.trackers.stonesoup.reflecting_transition` predicts the mean of the linear
    model's prediction reflected by :func:`rfstudy.trackers.kalman.reflect_states` (as the cv
    filter does) and the covariance J F P F^T J^T + Q of its Jacobian J, beyond the sector's edge,
    beyond the far arc and inside; the cartesian state space is refused."""
    from datetime import timedelta

    from stonesoup.models.transition.linear import CombinedLinearGaussianTransitionModel, ConstantVelocity
    from stonesoup.predictor.kalman import ExtendedKalmanPredictor, KalmanPredictor
    from stonesoup.types.state import GaussianState

    from rfstudy.trackers.kalman import reflect_states
    from rfstudy.trackers.stonesoup import reflecting_transition

    dt, hw = 0.064, np.radians(60.0)
    bounds = (-hw, hw, 10.0, 50.0)
    linear = CombinedLinearGaussianTransitionModel([ConstantVelocity(np.radians(300.0) ** 2 * dt),
                                                    ConstantVelocity(25.0 * dt)])
    reflecting = ExtendedKalmanPredictor(reflecting_transition(linear, bounds))
    plain = KalmanPredictor(linear)
    rng = np.random.default_rng(1)
    t0 = datetime(2026, 1, 1)
    t1 = t0 + timedelta(seconds=dt)
    for x, reflected in (([hw - 0.01, 0.5, 30.0, 2.0], True), ([0.1, 0.2, 49.9, 8.0], True), ([0.0, 0.1, 30.0, 0.0], False)):
        A = rng.standard_normal((4, 4))
        prior = GaussianState(np.array(x)[:, None], A @ A.T * 0.01 + np.eye(4) * 1e-3, timestamp=t0)
        got, ref = reflecting.predict(prior, timestamp=t1), plain.predict(prior, timestamp=t1)
        x_ref, J = reflect_states(np.asarray(ref.state_vector, float).T, bounds)
        F, Q = linear.matrix(time_interval=t1 - t0), linear.covar(time_interval=t1 - t0)
        assert np.allclose(np.asarray(got.state_vector, float).ravel(), x_ref[0], atol=1e-12)
        assert np.allclose(np.asarray(got.covar, float), J[0] @ F @ prior.covar @ F.T @ J[0].T + Q, rtol=1e-9, atol=1e-14)
        assert reflected != np.allclose(np.asarray(got.state_vector, float), np.asarray(ref.state_vector, float))
    with pytest.raises(ParamsError, match="stonesoup.reflect_at_edges.*polar"):
        load("ci", **{"stonesoup.reflect_at_edges": True, "stonesoup.coordinates": "cartesian"})
