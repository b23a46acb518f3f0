"""``base_tracker: cv`` (rfstudy.trackers.plus.history): the rows of ddpm_plus / cnn_plus on the cv
filter's tracks with a window of their history (their checkpoint resume: tests/test_plus.py)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rfstudy.core.params import ParamsError, load
from rfstudy.estimators.beams import BeamSelector
from rfstudy.estimators.features import distance_to_rho, state_bounds
from rfstudy.sim.echo import equal_powers
from rfstudy.sim.scene import Scene, initial_beams, simulate_block
from rfstudy.study.closed_loop import ClosedLoop
from rfstudy.study.pretraining import simulate_rows
from rfstudy.trackers.cv import GatedCVTracker
from rfstudy.trackers.plus.history import CVHistory, history_features
from rfstudy.trackers.plus.rows import unpack_rows
from rfstudy.core.types import Observation

pytestmark = pytest.mark.usefixtures("torch_one_thread")

CV = {"system.reflectivity_offset_db": 100.0, "clutter.total_power_dbm": -200.0, "ddpm_plus.device": "cpu",
      "cnn_plus.device": "cpu", "plus.base_tracker": "cv"}


@pytest.fixture(scope="module")
def params():
    return load("ci", **CV)


def _blocks(params, n_targets, seed, n):
    """Observations of a scene with fixed initial beams: (obs with the truth, next truth)."""
    scene = Scene(params, n_targets, seed=seed)
    beams = np.asarray(initial_beams(params), dtype=int)
    out = []
    for l in range(n):
        truth = scene.truth()
        powers = equal_powers(params, len(beams))
        blk = simulate_block(scene, beams, powers, seed=seed, block=l)
        scene.advance()
        out.append((Observation(block=l, echo=blk.echo, transmit=blk.transmit, beams=beams, powers=powers,
                                training=True, truth=truth), scene.truth()))
    return out


def test_the_base_is_the_cv_filter_on_the_detections_and_the_window_is_the_past(params):
    q, window = 3, 2
    bounds = state_bounds(params)
    hist = CVHistory(params, q, window=window, bounds=bounds, seed=0)
    ref = GatedCVTracker(params, q, seed=0)          # the same filter, truth at block 0 only
    V = BeamSelector(params).vectors(np.asarray(initial_beams(params), dtype=int))
    names = history_features(window)
    rows = []
    for l, (obs, _) in enumerate(_blocks(params, q, 0, 12)):
        obs = obs if l == 0 else dataclasses.replace(obs, training=False, truth=None)
        c, base = hist.observe(obs, V)
        ref.observe(obs)
        assert c.shape == (q, len(names)) and np.isfinite(c).all()
        pred = ref.predict()
        np.testing.assert_allclose(unpack_rows(base)[0], pred.angles[0], atol=1e-12)
        np.testing.assert_allclose(base[:, 2], distance_to_rho(pred.distances[0], **bounds), atol=1e-12)
        rows.append(c)
    rows = np.asarray(rows)                           # (L, Q, d_c)
    i, a = names.index("du_innovation"), names.index("associated")
    for k in range(1, window + 1):
        np.testing.assert_array_equal(rows[k:, :, names.index(f"du_innovation_{k}")], rows[:-k, :, i])
        np.testing.assert_array_equal(rows[k:, :, names.index(f"associated_{k}")], rows[:-k, :, a])
    assert rows[1:, :, a].mean() > 0.5               # loud, no clutter: most tracks get their detection
    assert np.all(rows[0, :, i] == 0)                # started on the truth: no innovation yet


def test_training_blocks_carry_the_truth_on_and_take_the_rows_from_a_shadow_on_the_detections(params):
    q = 3
    hist = CVHistory(params, q, window=2, bounds=state_bounds(params), seed=0)
    ref = GatedCVTracker(params, q, seed=0)          # cv in its training blocks: corrected with the truth
    shadow = GatedCVTracker(params, q, seed=0)       # and the same filter on the detections only
    V = BeamSelector(params).vectors(np.asarray(initial_beams(params), dtype=int))
    for l, (obs, _) in enumerate(_blocks(params, q, 0, 10)):
        c, base = hist.observe(obs, V)
        ref.observe(obs)
        shadow.observe(obs if l == 0 else dataclasses.replace(obs, training=False, truth=None))
        np.testing.assert_allclose(hist.cv.kf.x, ref.kf.x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(unpack_rows(base)[0], shadow.predict().angles[0], atol=1e-12)
    infer = dataclasses.replace(_blocks(params, q, 0, 11)[-1][0], training=False, truth=None)
    _, base = hist.observe(infer, V)                 # inference: the truth-carried tracks go on
    ref.observe(infer)
    np.testing.assert_allclose(unpack_rows(base)[0], ref.predict().angles[0], atol=1e-12)


def test_pretraining_rows_label_each_track_with_its_assigned_truth(params):
    c, x, base = simulate_rows(params, 3, [10000])
    n = params.plus.pretrain_blocks * 3
    assert c.shape == (n, len(history_features(params.plus.history_blocks)))
    assert x.shape == base.shape == (n, 3)
    # residual labels: the truth is near the track where the filter tracks (most rows)
    assert np.median(np.abs(x[:, 0])) < 0.02
    c2, _, _ = simulate_rows(params, 3, [10001])
    assert not np.allclose(c[:30], c2[:30])


def test_untrained_rows_predict_the_cv_base(params):
    p = params.with_overrides(**{"plus.pretrain_scenes": 0})
    loop = ClosedLoop(p, "ddpm_plus", 3, 0)
    loop.step()                                      # block 0: nothing learned before its prediction
    base = loop.tracker.rows()[1]
    np.testing.assert_allclose(np.sin(loop.last_prediction.angles[0]), base[:, 0], atol=1e-12)


def test_cv_rows_refuse_recurrent_tracks():
    with pytest.raises(ParamsError, match=r"plus\.base_tracker.*needs plus\.recurrent: false"):
        load("ci", **{"plus.base_tracker": "cv", "plus.recurrent": True})
    with pytest.raises(ParamsError, match=r"plus\.base_tracker"):
        load("ci", **{"plus.base_tracker": "kalman"})
