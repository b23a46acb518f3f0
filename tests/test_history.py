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
        truth = np.stack([obs.truth.angles, obs.truth.distances], axis=1)
        if l > 0 and shadow.uses_doppler:   # the shadow's rate locked on the truth's (cv.range_rate)
            own = np.abs(shadow.kf.x[:, 0] - truth[:, 0]) < 2 * shadow.meas_std[0]
            shadow.truth_doppler_update(shadow.estimates(obs), truth, tracks=~shadow.locked(shadow.kf.P) & own)
        shadow.remember_truth(truth)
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


def test_the_point_of_the_samples_is_their_median_per_target():
    """Prediction.rule: median = per target the median angle and distance of the K samples (one
    wild draw moves the mean, not the median); mean = the paper's point; K = 1 is the sample."""
    from rfstudy.core.types import Prediction
    a = np.array([[0.10, -0.5], [0.11, -0.52], [0.12, -0.51], [0.90, -0.50]])      # (K = 4, Q = 2)
    d = np.array([[20.0, 40.0], [21.0, 41.0], [22.0, 39.0], [90.0, 40.5]])
    med = Prediction(a, d, rule="median").point()
    np.testing.assert_allclose(med.angles, [0.115, -0.505])
    np.testing.assert_allclose(med.distances, [21.5, 40.25])
    mean = Prediction(a, d).point()
    np.testing.assert_allclose(mean.distances, d.mean(0))
    assert abs(mean.angles[0] - 0.115) > 0.1                    # the wild draw pulls the mean
    one = Prediction(a[:1], d[:1], rule="median").point()
    np.testing.assert_array_equal(one.angles, a[0])
    with pytest.raises(ValueError, match="point rule"):
        Prediction(a, d, rule="mode")
    with pytest.raises(ParamsError, match="ddpm_plus.point"):
        load("ci", **{"ddpm_plus.point": "mode"})


def test_the_median_point_changes_the_score_only_and_records_the_means(params):
    """With the rows on the cv tracks and the beams on the samples nothing feeds the point back: a
    run with ddpm_plus.point: median probes the same beams as with mean, and its *_sample_mean
    columns are the mean run's own scores, block by block."""
    from rfstudy.study.closed_loop import SAMPLE_MEAN_SCORES
    med = ClosedLoop(params, "ddpm_plus", 3, 0).run()
    mean = ClosedLoop(params.with_overrides(**{"ddpm_plus.point": "mean"}), "ddpm_plus", 3, 0).run()
    assert params.ddpm_plus.point == "median"
    assert not any(c.endswith("_sample_mean") for c in mean.columns)
    for c in ("beams", "next_beams", "true_angles_deg"):
        assert med[c].equals(mean[c])
    for k in SAMPLE_MEAN_SCORES:
        np.testing.assert_array_equal(med[f"{k}_sample_mean"].to_numpy(), mean[k].to_numpy())
    inf = med["phase"] == "inference"
    assert (med.loc[inf, "rsse_angle_deg_assign"] != med.loc[inf, "rsse_angle_deg_assign_sample_mean"]).any()


def test_cnn_plus_on_the_l1_loss_regresses_the_median():
    """cnn_plus.loss: l1 trains the regressor for the conditional median, mse (the paper's) for the
    mean: on x = c + a skewed noise (mostly 0, sometimes +4) the two land on either side."""
    import torch
    from rfstudy.models import generator, init_parameters_, train_epochs
    from rfstudy.models.cnn import CNNRegressor, cnn_loss

    g = generator(0)
    c = torch.rand(1024, 4, generator=g) * 2 - 1
    tail = (torch.rand(1024, 1, generator=g) < 0.2).float() * 4.0          # median 0, mean +0.8
    x = c[:, :3] + tail
    out = {}
    for kind in ("mse", "l1"):
        torch.manual_seed(0)
        m = init_parameters_(CNNRegressor(3), generator(1))
        opt = torch.optim.Adam(m.parameters(), lr=3e-3)
        train_epochs(lambda xb, cb: cnn_loss(m, xb, cb, kind), opt, [x, c], epochs=25, batch_size=256,
                     generator=generator(2))
        with torch.no_grad():
            out[kind] = float((m(c) - c[:, :3]).mean())
    assert abs(out["l1"]) < 0.25 and abs(out["mse"] - 0.8) < 0.25, out
    with pytest.raises(ValueError, match="unknown loss"):
        cnn_loss(m, x, c, "huber")
    with pytest.raises(ParamsError, match="cnn_plus.loss"):
        load("ci", **{"cnn_plus.loss": "huber"})
