"""The range rate from the Doppler (``cv.range_rate: doppler``): the aliased rate of the
angle-Doppler fit, its unwrapping, the filter's range-rate update, the lock's check and what it
gives the distances."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from rfstudy.core.params import ParamsError, load
from rfstudy.estimators import doa
from rfstudy.sim.scene import BlockWalk
from rfstudy.study.closed_loop import ClosedLoop
from rfstudy.trackers import make_tracker
from rfstudy.trackers.kalman import ConstantVelocityKF

LOUD = {"system.reflectivity_offset_db": 100.0, "clutter.total_power_dbm": -200.0}
DOPPLER = {**LOUD, "cv.range_rate": "doppler"}


def test_an_aliased_rate_unwraps_to_the_true_one_about_any_reference_within_half_a_span():
    P = load("ci")
    lam, ts = P.wavelength, P.system.slot_duration_s
    span = lam / (2 * ts)
    assert span == pytest.approx(5.3534, abs=1e-3)                     # 28 GHz, 1 ms slots
    rng = np.random.default_rng(0)
    v = rng.uniform(-20, 20, 500)
    omega = np.angle(np.exp(2j * np.pi * (2 * v / lam) * ts))          # the Doppler phase per slot, aliased
    aliased = doa.aliased_range_rate(omega, wavelength=lam, slot_duration_s=ts)
    assert np.all(np.abs(aliased) <= span / 2 + 1e-12)
    ref = v + rng.uniform(-0.49, 0.49, v.size) * span
    np.testing.assert_allclose(doa.unwrap_range_rate(aliased, ref, span), v, atol=1e-9)
    off = doa.unwrap_range_rate(aliased, v + 0.51 * span, span)        # a reference over half a span away
    np.testing.assert_allclose(off - v, span, atol=1e-9)


def test_the_relax_detections_carry_each_targets_range_rate():
    """On loud blocks the detection nearest each target has its radial velocity modulo the span,
    to millimetres a second for most (the quick profile's 64 slots: a median of 5e-5 m/s)."""
    P = load("ci", **LOUD)
    span = P.wavelength / (2 * P.system.slot_duration_s)
    walk = BlockWalk(P, 3, seed=2)
    err = []
    for _ in range(8):
        vr, th = walk.scene.radial_velocity.copy(), walk.scene.angles.copy()
        blk, _ = walk.next()
        est, rate = doa.relax_targets(blk.echo, blk.transmit, 3, P)
        ref = doa.estimate_targets(blk.echo, blk.transmit, 3, P, method="relax")
        np.testing.assert_array_equal(est.angles, ref.angles)
        np.testing.assert_array_equal(est.distances, ref.distances)
        j = np.argmin(np.abs(est.angles[None] - th[:, None]), axis=1)
        err.append(doa.unwrap_range_rate(rate[j], vr, span) - vr)
    err = np.abs(np.concatenate(err))
    assert np.median(err) < 0.01 and np.mean(err < 0.05) > 0.7


def test_the_range_rate_update_after_the_position_update_is_the_joint_update():
    rng = np.random.default_rng(1)
    kf = ConstantVelocityKF(0.064, (np.radians(300.0), 5.0))
    kf.initialise(rng.normal(size=(4, 2)), (0.01, 1.0), (0.5, 3.0))
    kf.predict()
    x0, P0 = kf.x.copy(), kf.P.copy()
    z, v = rng.normal(size=(4, 2)), rng.normal(size=4)
    std, vstd = (0.01, 1.0), 0.05
    kf.update(z, std)
    kf.update_rate(v, vstd)
    H = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    R = np.diag([std[0] ** 2, std[1] ** 2, vstd ** 2])
    for q in range(4):                                                  # the 3-D update by hand
        S = H @ P0[q] @ H.T + R
        K = P0[q] @ H.T @ np.linalg.inv(S)
        np.testing.assert_allclose(kf.x[q], x0[q] + K @ (np.r_[z[q], v[q]] - H @ x0[q]), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(kf.P[q], (np.eye(4) - K @ H) @ P0[q], rtol=1e-7, atol=1e-12)
    before = kf.x.copy()
    kf.update_rate(np.full(4, np.nan), vstd)                            # no rate: nothing moves
    np.testing.assert_array_equal(kf.x, before)


def test_the_doppler_takes_the_level_bias_out_of_the_distances():
    """genie_cv (track q is target q): with the range rate from the Doppler the inference distances
    are several times closer to the truth than from the calibrated amplitudes alone; the angles do
    not move (the filter's angle and distance are separate)."""
    inf = {}
    for rr in ("none", "doppler"):
        t = ClosedLoop(load("ci", **LOUD, **{"cv.range_rate": rr}), "genie_cv", 3, 1).run()
        inf[rr] = t[t["phase"] == "inference"]
    dist = {rr: float(t["rsse_distance_m_index"].mean()) for rr, t in inf.items()}
    assert dist["doppler"] < dist["none"] / 3
    assert (inf["doppler"]["diag_doppler"] > 0.5).all()
    np.testing.assert_allclose(inf["doppler"]["rsse_angle_deg_index"], inf["none"]["rsse_angle_deg_index"], rtol=0.2)


def test_a_track_locked_a_span_off_forgets_its_rate():
    """The lock's check: distance innovations that run off by a span's distance a block (the rate
    unwrapped a whole span away) reset the track's rate variance; a steady bias with noise does not."""
    P = load("ci", **DOPPLER)
    tr = make_tracker("cv", P, 3, seed=0)
    tr.kf.initialise(np.array([[0.0, 20.0], [0.3, 30.0], [-0.3, 40.0]]), (0.01, 0.1), (0.1, 0.01))
    W, step = tr.check_blocks, tr.rate_span * tr.kf.dt
    rng = np.random.default_rng(0)
    used = np.ones(3, bool)
    for k in range(W):
        tr.check_drift(np.array([step * k, 2.0 + rng.normal(0, 1.0), -step * k]), used)
    assert tr.n_unlocks == 2
    assert tr.kf.P[0, 3, 3] == tr.kf.P[2, 3, 3] == pytest.approx(tr.rate_std[1] ** 2)
    assert tr.kf.P[1, 3, 3] == pytest.approx(1e-4) and tr.locked(tr.kf.P).tolist() == [False, True, False]


def test_the_rate_in_the_association_keeps_a_crossing_pair_apart():
    """Two locked tracks that cross (same angle, distances within the noise) and have different
    range rates: on (theta, d) alone each takes the other's detection, which is nearer in both;
    with ``cv.doppler_association_std_mps`` each takes the one with its own Doppler."""
    P = load("ci", **DOPPLER)
    taken = {}
    for std in (0.0, 1.0):
        tr = make_tracker("cv", P.with_overrides(**{"cv.doppler_association_std_mps": std}), 2, seed=0)
        tr.kf.initialise(np.array([[0.20, 30.0], [0.20, 31.0]]), (0.01, 0.1), (0.1, 0.01))
        tr.kf.x[:, 3] = [1.0, -1.5]                                    # range rates [m/s]
        T = tr.kf.dt
        pred_d = tr.kf.x[:, 2] + tr.kf.x[:, 3] * T
        wrap = lambda v: doa.unwrap_range_rate(v, 0.0, tr.rate_span)     # aliased as a detection is
        z = np.array([[0.2001, pred_d[1] - 0.2, wrap(1.0)],              # near track 1, track 0's Doppler
                      [0.1999, pred_d[0] + 0.2, wrap(-1.5)]])            # near track 0, track 1's Doppler
        assert tr.uses_doppler and tr.locked(tr.kf.P).all()
        tr.track(z, None)
        taken[std] = tr.assigned.tolist()
        assert tr.associated.all()
    assert taken == {0.0: [1, 0], 1.0: [0, 1]}


@pytest.mark.parametrize("key,value,match", [("cv.range_rate", "sonar", "must be one of none, doppler"),
                                             ("cv.doppler_std_mps", 0.0, "must be positive"),
                                             ("cv.doppler_association_std_mps", -1.0, "with cv.association mahalanobis"),
                                             ("cv.doppler_check_blocks", -1, r"must be in \[0"),
                                             ("cv.level_refit_blocks", 2, "must be 0 or at least 4"),
                                             ("cv.level_refit_span_m", 0.0, "must be positive")])
def test_bad_doppler_settings_are_named(key, value, match):
    with pytest.raises(ParamsError, match=key.replace(".", r"\.") + ".*" + match):
        load("ci", **{key: value})


def test_ddpm_plus_takes_the_tracks_distance_and_corrects_the_angles():
    """``plus.distance_from: base``: every draw's distance is the cv track's predicted distance (the
    base row), the angles are the model's; ``model`` keeps the model's distances."""
    P = load("ci", **DOPPLER, **{"ddpm_plus.device": "cpu", "plus.pretrain_scenes": 0})
    got = {}
    for rule in ("base", "model"):
        loop = ClosedLoop(P.with_overrides(**{"plus.distance_from": rule}), "ddpm_plus", 3, 0)
        loop.run(P.system.n_train_blocks + 4)
        tr = loop.tracker
        assert tr.gate.use_echo is not False and tr.norm_c.fitted
        pred, base = tr.predict(), tr.history.prediction()
        got[rule] = pred, base
    pred, base = got["base"]
    np.testing.assert_allclose(pred.distances, np.broadcast_to(base.distances, pred.distances.shape), rtol=1e-9)
    assert not np.allclose(pred.angles, base.angles)
    pred, base = got["model"]
    assert not np.allclose(pred.distances, np.broadcast_to(base.distances, pred.distances.shape))


def test_a_detector_without_a_doppler_leaves_the_filter_as_it_was():
    """``cv.range_rate: doppler`` with ESPRIT detections (no range rate): no track is ever locked,
    and the run equals ``range_rate: none`` block for block."""
    runs = [ClosedLoop(load("ci", **LOUD, **{"cv.detector": "esprit", "cv.range_rate": rr}), "cv", 3, 0).run()
            for rr in ("none", "doppler")]
    cols = [c for c in runs[0].columns if not c.startswith("time_")]
    pd.testing.assert_frame_equal(runs[0][cols], runs[1][cols])


def test_a_locked_track_refits_a_wrong_level_and_its_distance_offset():
    """``cv.level_refit_blocks``: a locked track whose level is 4 dB off (it follows another target
    than the one it was calibrated on) and whose distance is 3 m off reads the amplitude distances
    0.79 times too near; moving radially at 8 m/s, its window of (amplitude, filter) distances gives
    the target's level and the offset, and the track takes both. A track with the right level, or
    one that does not move radially enough, keeps its level. Without the refit the offset stays."""
    rng = np.random.default_rng(3)
    levels = np.array([4.0, 0.0, 4.0])                                  # the targets' true levels [dB]
    rates = np.array([-8.0, 6.0, 0.05])                                 # [m/s]; target 2 hardly moves radially
    got = {}
    for W in (0, 32):
        P = load("ci", **DOPPLER, **{"cv.level_refit_blocks": W, "cv.level_refit_span_m": 3.0})   # 4 m a window
        tr = make_tracker("cv", P, 3, seed=0)
        d = np.array([30.0, 20.0, 35.0])
        tr.kf.initialise(np.column_stack([[-0.4, 0.0, 0.4], d + [3.0, 0.5, 3.0]]), (0.01, 0.1), (0.1, 0.01))
        tr.kf.x[:, 3] = rates
        T = tr.kf.dt
        for _ in range(80):                                             # 10 m at 8 m/s (ci: 16 ms blocks)
            d = d + rates * T
            raw = d * 10 ** (-levels / 40) * (1 + 0.003 * rng.normal(size=3))
            z = np.column_stack([[-0.4, 0.0, 0.4], raw, doa.unwrap_range_rate(rates, 0.0, tr.rate_span)])
            tr.track(z, None)
        got[W] = (tr.kf.x[:, 2] - d, tr.level_db.copy(), tr.diagnostics().get("refits"))
    err, level, refits = got[32]
    assert refits == 1 and abs(level[0] - 4.0) < 0.3 and level[1] == level[2] == 0.0
    assert abs(err[0]) < 0.5 and abs(got[0][0][0]) > 2.0                # the offset mended only with the refit
    assert got[0][2] is None and np.all(got[0][1] == 0.0)


def test_a_bounce_off_the_cell_edge_is_read_from_the_doppler():
    """cv.doppler_bounce_mps: a locked track 0.3 m inside R_cell moving out at 10 m/s whose target
    has bounced (rate -10 m/s): on its own side the aliased Doppler unwraps to 11.4 m/s, a wrong
    alias that the lock would then hold; with the bounce read it takes the other side, -10 m/s. A
    track far from the edges never goes over."""
    got = {}
    for margin in (0.0, 0.5):
        P = load("ci", **DOPPLER, **{"cv.doppler_bounce_mps": margin})
        tr = make_tracker("cv", P, 2, seed=0)
        R = P.system.r_cell_m
        tr.kf.initialise(np.array([[0.1, R - 0.3], [-0.3, 25.0]]), (0.01, 0.05), (0.01, 0.01))
        tr.kf.x[:, 3] = [10.0, 10.0]
        T = tr.kf.dt
        pred = tr.kf.x[:, 2] + tr.kf.x[:, 3] * T
        truth_rate = np.array([-10.0, 10.0])
        z = np.column_stack([[0.1, -0.3], [R - 0.3, pred[1]], doa.unwrap_range_rate(truth_rate, 0.0, tr.rate_span)])
        assert tr.locked(tr.kf.P).all()
        tr.track(z, None)
        got[margin] = (tr.kf.x[:, 3].copy(), tr.diagnostics().get("bounces"))
    assert got[0.0][0][0] == pytest.approx(-10.0 + 4 * tr.rate_span, abs=0.05)   # 11.4: the wrong alias
    assert got[0.5][0][0] == pytest.approx(-10.0, abs=0.05) and got[0.5][1] == 1.0
    assert got[0.5][0][1] == pytest.approx(10.0, abs=0.05) and got[0.0][1] is None


def test_a_spurious_detection_of_an_unresolved_pair_is_not_taken():
    """cv.merge_deg: two locked tracks 0.8 deg apart (tuning seed 100, block 204) get one merged
    detection between them and a spurious one 1.5 deg beyond, a sidelobe with the merged one's
    Doppler. Without the key the track given the spurious one is updated onto it (its angular
    rate taken from the jump); with it that track coasts on its prediction, without a miss, and
    the track given the merged one is updated. A spurious-looking detection with another Doppler
    is a target the angle-Doppler fit resolved, and is taken; a track far from any other never
    coasts; bad values are named."""
    P0 = load("ci", **DOPPLER)
    start = np.radians([22.2, 21.4, -30.0])
    z = np.column_stack([np.radians([21.65, 23.7, -30.0]), [40.0, 45.0, 30.0], [1.05, 1.04, 2.0]])

    def step(merge, rates=None):
        tr = make_tracker("cv", P0.with_overrides(**{"cv.merge_deg": merge}), 3, seed=0)
        tr.kf.initialise(np.column_stack([start, [40.0, 49.0, 30.0]]), (0.01, 0.05), (0.01, 0.01))
        assert tr.locked(tr.kf.P).all()
        zz = z.copy() if rates is None else np.column_stack([z[:, :2], rates])
        tr.track(zz, None)
        return tr

    off, on = step(0.0), step(1.0)
    assert list(off.assigned[:2]) == [1, 0] and list(on.assigned[:2]) == [1, 0]  # the spurious one to track 0
    assert off.associated.all() and abs(off.kf.x[0, 0] - start[0]) > np.radians(0.5)
    assert list(on.associated) == [False, True, True] and on.kf.x[0, 0] == pytest.approx(start[0], abs=1e-12)
    assert on.missed[0] == 0 and on.coasting[0] == 1 and on.diagnostics()["coasts"] == 1.0
    assert "coasts" not in off.diagnostics()
    resolved = step(1.0, rates=[1.05, 2.2, 2.0])                    # another Doppler: a second target
    assert resolved.associated.all() and resolved.coasting[0] == 0
    assert not step(0.1).coasting.any()                              # the pair is 0.8 deg apart
    for key, value in (("cv.merge_deg", -1.0), ("cv.merge_step_deg", -1.0), ("cv.merge_rate_mps", -0.1),
                       ("cv.merge_blocks", 0)):
        with pytest.raises(ParamsError, match=key.replace(".", r"\.")):
            load("ci", **{key: value})


def test_a_pair_coasts_at_most_merge_blocks_in_a_row():
    """cv.merge_blocks: the same unresolved pair block after block coasts its track that many
    blocks, then that track is updated again, and a block in which it is not coasted starts its
    count again."""
    P = load("ci", **DOPPLER, **{"cv.merge_deg": 1.0, "cv.merge_blocks": 2})
    tr = make_tracker("cv", P, 2, seed=0)
    start = np.radians([22.2, 21.4])
    tr.kf.initialise(np.column_stack([start, [40.0, 49.0]]), (0.01, 0.05), (0.01, 0.01))
    def block(t):
        x = t.kf.x.copy()
        pred = x[:, 0] + x[:, 1] * t.kf.dt
        t.track(np.column_stack([[pred[1] + 0.004, pred[0] + np.radians(1.5)], [40.0, 45.0], [1.05, 1.04]]), None)
        return bool(t.associated[0])

    seen = [block(tr)]
    again = make_tracker("cv", P, 2, seed=0)            # the run of coasts is state: a resumed track goes on counting
    again.load_state_dict(tr.state_dict())
    assert again.coasting[0] == 1 and again.n_coasts == 1
    seen += [block(tr), block(tr)]
    assert seen == [False, False, True] and tr.coasting[0] == 0
    assert [block(again), block(again)] == [False, True]


def test_a_missed_track_of_a_close_pair_counts_its_miss():
    """cv.merge_deg: a track of a close pair that the assignment leaves without a detection (none
    inside its gate) misses as always (its miss counted, towards its restart), and it does not make
    its neighbour coast: the coast is for a track given the pair's sidelobe."""
    P = load("ci", **DOPPLER, **{"cv.merge_deg": 1.0})
    tr = make_tracker("cv", P, 2, seed=0)
    start = np.radians([22.2, 21.4])
    tr.kf.initialise(np.column_stack([start, [40.0, 49.0]]), (0.01, 0.05), (0.01, 0.01))
    z = np.column_stack([np.radians([21.0, -40.0]), [49.0, 30.0], [1.05, 1.05]])   # track 0: none of its own
    tr.track(z, None)
    assert list(tr.associated) == [False, True] and list(tr.missed) == [1, 0]
    assert not tr.coasting.any() and tr.n_coasts == 0
