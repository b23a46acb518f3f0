"""The gated constant-velocity tracker (cv), its genie (genie_cv), the tracking references and the
honest scores: angle-only assignment and Student t bands."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.optimize import linear_sum_assignment

from rfstudy.core.params import load
from rfstudy.estimators import metrics
from rfstudy.study import diagnostics, runner
from rfstudy.study.closed_loop import ClosedLoop
from rfstudy.trackers import make_tracker
from rfstudy.trackers.stonesoup import _stamp

LOUD = {"system.reflectivity_offset_db": 100.0, "clutter.total_power_dbm": -200.0}


@pytest.fixture(scope="module")
def loud():
    return load("ci", **LOUD)


def test_angle_assignment_is_the_optimal_assignment_on_angle_alone():
    rng = np.random.default_rng(0)
    ta, ea = rng.uniform(-1, 1, (50, 6)), rng.uniform(-1, 1, (50, 6))
    td, ed = rng.uniform(10, 50, (50, 6)), rng.uniform(10, 50, (50, 6))
    want = []
    for t, e in zip(ta, ea):                                     # Hungarian on the squared angle error
        r, c = linear_sum_assignment((t[:, None] - e[None, :]) ** 2)
        want.append(np.degrees(np.sqrt(((t[r] - e[c]) ** 2).sum())))
    np.testing.assert_allclose(metrics.DEG * metrics.rsse_by_sorting(ta, ea), want, rtol=1e-12)
    sc = metrics.score(ta, ea, td, ed, load("ci"))
    np.testing.assert_allclose(sc["rsse_angle_deg_assign"], want, rtol=1e-12)
    joint = metrics.rsse_by_assignment(ta, ea, td, ed, eta=1e-3)
    np.testing.assert_allclose(sc["rsse_angle_deg_assign_joint"], joint.angle_deg)
    assert np.all(sc["rsse_angle_deg_assign"] <= sc["rsse_angle_deg_assign_joint"] + 1e-9)   # optimal on angle


def test_bands_are_student_t():
    assert np.isclose(metrics.band95(1.0, 3) * np.sqrt(3), 4.302652729749464)
    assert metrics.band95(2.0, 1) == 0.0
    t = pd.DataFrame({"method": "m", "Q": 3, "seed": [0, 1, 2], "phase": "inference", "x": [1.0, 2.0, 4.0]})
    s = runner.summarise(t, metrics=("x",))
    assert np.isclose(s["x_ci95"].iloc[0], 4.302652729749464 * np.std([1, 2, 4], ddof=1) / np.sqrt(3))


def test_cv_tracks_and_beats_the_plain_kf_without_clutter(loud):
    rows = {m: pd.concat([ClosedLoop(loud, m, 3, s).run() for s in (0, 1)]) for m in ("cv", "genie_cv", "kf", "esprit")}
    inf = {m: t[t["phase"] == "inference"] for m, t in rows.items()}
    mean = {m: float(t["rsse_angle_deg_index"].mean()) for m, t in inf.items()}
    assert mean["cv"] < mean["kf"]
    assert (inf["cv"]["diag_associated"] > 0).all()
    refs = diagnostics.tracking_references(rows["esprit"], loud)
    assert set(refs["method"]) == {"persistence", "truth_cv"}
    assert float(refs[refs["method"] == "truth_cv"]["rsse_angle_deg_index"].mean()) < \
        float(refs[refs["method"] == "persistence"]["rsse_angle_deg_index"].mean())


def test_persistence_is_the_truth_of_the_block_before():
    t = pd.DataFrame({"seed": 0, "Q": 1, "method": "x", "block": [0, 1, 2], "phase": "inference",
                      "true_angles_deg": ["1", "2", "4"], "true_distances_m": ["10", "12", "13"]})
    refs = diagnostics.tracking_references(t, load("ci"))
    p = refs[refs["method"] == "persistence"]
    np.testing.assert_allclose(p["rsse_angle_deg_index"], [1.0, 2.0])
    np.testing.assert_allclose(p["rsse_distance_m_index"], [2.0, 1.0])
    c = refs[refs["method"] == "truth_cv"]                       # 2 x_2 - x_1 = 3 against 4
    np.testing.assert_allclose(c["rsse_angle_deg_index"], [1.0])


def test_genie_is_given_the_truth_and_cv_is_not(loud):
    seen = {}
    for name in ("cv", "genie_cv"):
        tr = make_tracker(name, loud, 3, seed=0)
        loop = ClosedLoop(loud, name, 3, 0)
        orig = loop.tracker.observe
        got = []
        loop.tracker.observe = lambda obs, orig=orig, got=got: (got.append(obs.truth is not None), orig(obs))
        loop.run()
        seen[name] = got
        assert tr.uses_truth == (name == "genie_cv")
    n_train = loud.system.n_train_blocks
    assert all(seen["genie_cv"]) and not any(seen["cv"][n_train:])


def resumed(params, method: str, seed: int, stop: int):
    """A closed loop stopped after ``stop`` blocks, and the table of a new loop that loaded its
    state and ran to the end: ``(stopped loop, resumed table)``."""
    a = ClosedLoop(params, method, 3, seed)
    a.run(stop)
    b = ClosedLoop(params, method, 3, seed)
    b.load_state_dict(a.state_dict())
    return a, b.run()


def assert_same_rows(want: pd.DataFrame, got: pd.DataFrame) -> None:
    """Two result tables equal in every column but the timings."""
    cols = [c for c in want.columns if not c.startswith("time_")]
    pd.testing.assert_frame_equal(want[cols], got[cols])


def test_cv_resumes_bit_for_bit(loud):
    a, tb = resumed(loud, "cv", 1, loud.system.n_train_blocks + 3)
    ta = a.run()
    assert_same_rows(ta, tb)
    assert loud.cv.range_rate == "doppler" and {"diag_doppler", "diag_unlocks"} <= set(ta.columns)   # its lock resumes too


def test_mahalanobis_association_is_the_hungarian_on_the_innovation_nis(loud):
    """cv.association mahalanobis: the cost of (track q, detection j) is the squared Mahalanobis
    distance of z_j - H x_q under S_q = H P_q H^T + R (= the filter's own NIS of that pair), the
    assignment optimal on it, and pairs outside the chi2_2 gate of cv.gate_prob coast."""
    from scipy.stats import chi2

    from rfstudy.trackers.association import assign, mahalanobis_cost
    from rfstudy.trackers.cv import GatedCVTracker

    rng = np.random.default_rng(3)
    tr = GatedCVTracker(load("ci", **LOUD, **{"cv.association": "mahalanobis"}), 3, seed=0)
    tr.start(np.column_stack([[-0.3, 0.1, 0.5], [20.0, 30.0, 40.0]]), tr.meas_std)
    tr.kf.predict()
    z = np.column_stack([rng.uniform(-0.6, 0.6, 3), rng.uniform(10, 50, 3)])
    cost, gate, misses = tr._association_cost(z, None)
    assert np.isclose(gate, chi2.ppf(0.9999, 2)) and misses
    for j in range(3):                                          # column j: every track's NIS of detection j
        np.testing.assert_allclose(cost[:, j], tr.kf.innovation_nis(np.repeat(z[j:j + 1], 3, 0), tr.meas_std), rtol=1e-10)
    idx, ok = assign(cost, gate)
    r, c = linear_sum_assignment(cost)
    assert list(idx[r]) == list(c) and list(ok) == list(cost[np.arange(3), idx] < gate)
    # with missed-detection hypotheses: the optimum over pairs and misses (brute force over every
    # partial one-to-one assignment), on a case where the forced assignment takes a far pair
    import itertools
    hard = np.array([[1.0, 2.0, 50.0], [1.5, 40.0, 60.0], [70.0, 80.0, 3.0]])
    for cm, g in ((hard, 10.0), (cost, gate), (rng.uniform(0, 30, (4, 4)), 12.0)):
        idx, ok = assign(cm, g, misses=True)
        q = cm.shape[0]
        got = sum(cm[i, idx[i]] if ok[i] else g for i in range(q))
        best = min(sum(cm[i, p[i]] if p[i] is not None and cm[i, p[i]] < g else g for i in range(q))
                   for p in itertools.permutations(list(range(cm.shape[1])) + [None] * q, q)
                   if len({x for x in p if x is not None}) == sum(x is not None for x in p))
        assert np.isclose(got, best)
    idx, ok = assign(hard, 10.0, misses=True)
    assert list(ok) == [True, True, True] and list(idx) == [1, 0, 2]       # track 1 takes 0, track 0 takes 1
    idx, ok = assign(hard, 1.2, misses=True)
    assert list(ok) == [True, False, False]                                # the others are missed
    np.testing.assert_allclose(mahalanobis_cost(np.zeros((1, 2)), np.eye(2)[None] * 4.0, [[2.0, 0.0], [0.0, 4.0]]),
                               [[1.0, 4.0]])
    # it runs in the closed loop and scores like a tracker (regime (a), ci)
    t = ClosedLoop(load("ci", **LOUD, **{"cv.association": "mahalanobis"}), "cv", 3, 0).run()
    assert np.isfinite(t["rsse_angle_deg_assign"]).all()


def test_the_largest_step_keeps_a_track_from_a_far_estimate():
    """cv.max_step_deg: an estimate inside the statistical gate but farther than the largest step
    from the track's prediction does not update it (the track coasts and counts a miss); 0 = none."""
    from rfstudy.trackers.cv import GatedCVTracker

    start = np.column_stack([[-0.3, 0.1, 0.5], [20.0, 30.0, 40.0]])
    # track 1's estimate 3 deg away (inside the gate of a freshly started track), the others on it
    z = start.copy()
    z[1, 0] += np.radians(3.0)
    got = {}
    for step in (0.0, 2.0, 4.0):
        tr = GatedCVTracker(load("ci", **LOUD, **{"cv.max_step_deg": step}), 3, seed=0)
        tr.start(start, tr.meas_std)
        tr.track(z, None)
        got[step] = (list(tr.associated), tr.kf.x[1, 0] - start[1, 0], tr.missed[1])
    assert got[0.0][0] == [True, True, True] and got[0.0][1] > np.radians(1.0)
    assert got[2.0][0] == [True, False, True] and abs(got[2.0][1]) < 1e-12 and got[2.0][2] == 1
    assert got[4.0][0] == [True, True, True] and np.isclose(got[4.0][1], got[0.0][1])
    with pytest.raises(Exception, match="cv.max_step_deg"):
        load("ci", **{"cv.max_step_deg": -1.0})


def test_a_restart_takes_only_a_free_estimate_inside_its_window():
    """cv.restart_window_deg: a track at its last allowed miss whose only free estimate is far away
    (a ghost of the detector, or another target) restarts on it without a window and coasts on with
    one (0 = anywhere, the tracker as it was)."""
    from rfstudy.trackers.cv import GatedCVTracker

    start = np.column_stack([[-0.3, 0.1, 0.5], [20.0, 30.0, 40.0]])
    z = start.copy()
    z[1] = [0.9, 35.0]                                     # track 1's target missed; a free estimate 46 deg away
    got = {}
    for window in (0.0, 10.0, 60.0):
        tr = GatedCVTracker(load("ci", **LOUD, **{"cv.restart_window_deg": window}), 3, seed=0)
        tr.start(start, tr.meas_std)
        tr.missed[1] = tr.restart_misses - 1
        tr.track(z, None)
        got[window] = (bool(tr.restarted[1]), float(tr.kf.x[1, 0]), int(tr.missed[1]))
    assert not any(tr.associated[[1]]) and tr.associated[[0, 2]].all()
    assert got[0.0][:2] == (True, 0.9) and got[60.0] == got[0.0]
    assert got[10.0][0] is False and abs(got[10.0][1] - 0.1) < 1e-12 and got[10.0][2] == tr.restart_misses
    with pytest.raises(Exception, match="cv.restart_window_deg"):
        load("ci", **{"cv.restart_window_deg": -1.0})


@pytest.mark.parametrize("method", ["cv", "stonesoup_gnn"])
def test_the_angle_doppler_detector_feeds_the_trackers(loud, method):
    """``cv.detector`` / ``stonesoup.detector: relax``: the tracker's detections are those of
    :func:`rfstudy.estimators.doa.angle_doppler` (through estimate_targets), and the loop resumes
    bit for bit on them."""
    key = "cv.detector" if method == "cv" else "stonesoup.detector"
    P = loud.with_overrides(**{key: "relax"})
    a, tb = resumed(P, method, 0, P.system.n_train_blocks + 2)
    ta = a.run()
    assert_same_rows(ta, tb)
    if method == "cv":
        from rfstudy.sim.scene import BlockWalk
        from rfstudy.estimators import doa
        blk = BlockWalk(P, 3, seed=0).simulate()
        z = make_tracker("cv", P, 3, seed=0).estimates(blk.observation(False))
        ref = doa.estimate_targets(blk.echo, blk.transmit, 3, P, method="relax")
        raw = doa.estimate_targets(blk.echo, blk.transmit, 3, P, method="relax", clip=False)
        np.testing.assert_array_equal(z[:, 0], ref.angles)
        assert P.cv.calibration_blocks > 0           # calibrated: the distances before the clip to the cell
        np.testing.assert_array_equal(z[:, 1], raw.distances)
        np.testing.assert_array_equal(np.clip(z[:, 1], P.system.r_min_m, P.system.r_cell_m), ref.distances)


# -- range calibration (cv.calibration_blocks) -------------------------------------------------------
def test_a_level_undoes_the_unit_reflectivity():
    """An amplitude distance of a target at level a is d 10^(-a/40) (distance_from_amplitude with
    |beta~| = 10^(a/20)); the level measured against the truth gives a back, the calibrated
    distance gives d back, and the level of several blocks is their median (0 dB with none)."""
    from rfstudy.estimators import doa
    from rfstudy.sim.scene import two_way_attenuation

    p = load("ci", **LOUD)
    d = np.array([12.0, 30.0, 47.0])
    a = np.array([-6.0, 0.0, 4.5])                                   # nominal levels [dB]
    mag = two_way_attenuation(d, p.wavelength) * 10 ** (a / 20) * 10 ** (p.system.reflectivity_offset_db / 20)
    dh = doa.distance_from_amplitude(mag, wavelength=p.wavelength, r_min=1.0, r_max=1e3,
                                     offset_db=p.system.reflectivity_offset_db)
    np.testing.assert_allclose(dh, d * 10 ** (-a / 40), rtol=1e-9)
    np.testing.assert_allclose(doa.reflectivity_level_db(d, dh), a, atol=1e-9)
    np.testing.assert_allclose(doa.calibrated_distance(dh, a, r_min=1.0, r_max=1e3), d, rtol=1e-9)
    assert doa.calibrated_distance(40.0, 6.0, r_min=10.0, r_max=50.0) == 50.0   # clipped to the cell
    levels = np.array([[1.0, np.nan, 2.0], [3.0, np.nan, 9.0], [2.0, np.nan, np.nan]])
    np.testing.assert_allclose(doa.level_of_blocks(levels), [2.0, 0.0, 5.5])


@pytest.mark.parametrize("method", ["genie_cv", "stonesoup_gnn"])
def test_calibrated_levels_are_the_targets_own_and_undo_their_bias(method):
    """With the training blocks calibrating, each track (output) holds its target's nominal
    reflectivity level (the scene's 20 log10 |beta~_q,1|, within the small AR(1) fluctuation and
    the detector's error), and the distances it is given in inference are the amplitude distances
    without that level's bias: cv's (through genie_cv, whose track q is target q) several times
    closer to the truth than the unit reflectivity's; Stone Soup's detection at a track's predicted
    angle scaled by that output's level."""
    key = "stonesoup" if method.startswith("stonesoup") else "cv"
    base = load("ci", **LOUD)
    runs = {}
    for n in (0, base.system.n_train_blocks):
        loop = ClosedLoop(base.with_overrides(**{f"{key}.calibration_blocks": n}), method, 3, 1)
        got = []
        if key == "cv":
            orig = loop.tracker.observe

            def observe(obs, tr=loop.tracker, orig=orig, got=got):
                orig(obs)
                if not obs.training:
                    ok = tr.associated
                    got.append(np.abs(tr.measured[ok, 1] - np.asarray(obs.truth.distances)[ok]))
            loop.tracker.observe = observe
        loop.run()
        runs[n] = loop, got
    loop = runs[base.system.n_train_blocks][0]
    np.testing.assert_allclose(loop.tracker.level_db, loop.scene._amp_nominal_db, atol=1.5)
    assert np.all(runs[0][0].tracker.level_db == 0.0)
    if key == "cv":
        err = {n: float(np.sqrt(np.mean(np.concatenate(g) ** 2))) for n, (_, g) in runs.items()}
        assert err[base.system.n_train_blocks] < err[0] / 3
        return
    tr, s = loop.tracker, base.system
    ts = _stamp(tr.block + 1, tr.dt)
    pred = np.array([tr._predicted(t, ts) for t in tr.owner])              # (Q, 2) (theta, d)
    amp = pred[:, 1] * 10 ** (-tr.level_db / 40)                           # their amplitude distances
    dets = [tr._detection((th, min(a, s.r_cell_m)), ts, tr.meas_model, amplitude_distance=a) for th, a in zip(pred[:, 0], amp)]
    for q, track in enumerate(tr.owner):
        own = list(tr._own_detections(track, dets))
        np.testing.assert_allclose([float(d.state_vector[1]) for d in own],
                                   np.clip(amp * 10 ** (tr.level_db[q] / 40), s.r_min_m, s.r_cell_m), rtol=1e-9)
        assert float(own[q].state_vector[1]) == pytest.approx(float(np.clip(pred[q, 1], s.r_min_m, s.r_cell_m)))
        assert all(c.measurement_model is tr.cal_model for c in own)
        assert own == dets and {hash(c) for c in own} == {hash(d) for d in dets}   # copies count as originals
        assert len(set(dets) - set(own)) == 0
    assert tr._own_detections(object(), dets) is None                       # a track no output owns


def test_calibration_off_is_the_unit_reflectivity_and_resumes(loud):
    """calibration_blocks 0 gives every track 0 dB; a run stopped inside the calibration blocks
    resumes to the same numbers."""
    off = ClosedLoop(loud.with_overrides(**{"cv.calibration_blocks": 0}), "cv", 3, 0)
    off.run()
    assert np.all(off.tracker.level_db == 0.0)
    p = loud.with_overrides(**{"cv.calibration_blocks": 6})
    full = ClosedLoop(p, "cv", 3, 0).run()
    assert_same_rows(full, resumed(p, "cv", 0, p.system.n_train_blocks - 3)[1])


@pytest.mark.parametrize("key", ["cv.calibrated_std_distance_m", "stonesoup.calibrated_std_distance_m"])
def test_a_calibrated_std_must_be_positive(key):
    from rfstudy.core.params import ParamsError

    with pytest.raises(ParamsError, match=key.replace(".", r"\.")):
        load("ci", **{key: 0.0})


def test_the_level_refit_resumes_bit_for_bit(loud):
    """cv.level_refit_blocks: its window, its integrated rates and the refitted levels are state; a
    run stopped in inference with windows half full and levels already refitted resumes to the
    same numbers (a short window that takes every fit, so that the refits happen at ci sizes)."""
    p = loud.with_overrides(**{"cv.level_refit_blocks": 4, "cv.level_refit_span_m": 0.05,
                               "cv.level_refit_min_db": 0.0, "cv.level_refit_sigmas": 0.0})
    full = ClosedLoop(p, "cv", 3, 1)
    tf = full.run()
    assert tf["diag_refits"].iloc[-1] > 0 and np.isfinite(full.tracker.refitted_db).any()
    assert_same_rows(tf, resumed(p, "cv", 1, p.system.n_train_blocks + 6)[1])


def test_straight_motion_runs_resumes_and_unwraps_about_its_own_rate(loud):
    """cv.motion straight: the loop runs and resumes bit for bit; the Doppler's reference is the
    predicted rate itself (the straight line has the centripetal term already)."""
    p = loud.with_overrides(**{"cv.motion": "straight"})
    full = ClosedLoop(p, "cv", 3, 1)
    tf = full.run()
    x = full.tracker.kf.x
    np.testing.assert_array_equal(full.tracker.rate_reference(x), x[:, 3])
    assert_same_rows(tf, resumed(p, "cv", 1, p.system.n_train_blocks + 4)[1])
    polar = ClosedLoop(loud, "cv", 3, 1).run()
    assert not np.allclose(polar["rsse_angle_deg_assign"], tf["rsse_angle_deg_assign"])
