"""ddpm_plus / cnn_plus (rfstudy.trackers.plus): the conditional machinery on an informative
conditioner, guidance as in eq:ddpm_score, features, association, checkpoints, parameter checks."""
from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from rfstudy.models import generator, init_parameters_, train_epochs
from rfstudy.models.ddpm import Denoiser, Schedule, ddpm_loss
from rfstudy.core.params import ParamsError, load
from rfstudy.study.runner import ClosedLoop
from rfstudy.study import pretraining
from rfstudy.study.closed_loop import build_tracker
from rfstudy.study.pretraining import rank_prior, rollout_rows, simulate_rows
from rfstudy.trackers.plus import (FEATURES_RECURRENT, FEATURES_SNAPSHOT, CNNPlusTracker, DDPMPlusTracker, associate,
                                   pack_rows, per_target_sample, unpack_rows)
from rfstudy.trackers.plus.components import validation_rsse_deg
from rfstudy.trackers.plus.rows import recurrent_features, snapshot_features, sorted_label_rows

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def trained():
    """A Denoiser (state 3, conditioner 1) trained on x = 2 c (1, 1, 1) + 0.05 noise, c ~ U(-1, 1)."""
    torch.set_num_threads(1)
    g = generator(0)
    c = torch.rand((2048, 1), generator=g) * 2 - 1
    x = 2.0 * c.repeat(1, 3) + 0.05 * torch.randn((2048, 3), generator=g)
    sched = Schedule(30, tau_start=1e-4, tau_end=0.2)
    model = init_parameters_(Denoiser(3, 1, hidden=64, n_levels=2, time_embed_dim=16), generator(1))
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    gen = generator(2)
    loss = lambda xb, cb: ddpm_loss(model, sched, xb, cb, p_drop=0.2, generator=gen)  # noqa: E731
    model.train()
    train_epochs(loss, opt, [x, c], epochs=40, batch_size=256, generator=gen)
    model.eval()
    return model, sched


def test_sample_mean_follows_an_informative_conditioner(trained):
    model, sched = trained
    conds = torch.tensor([[-0.8], [0.0], [0.7]])
    with torch.inference_mode():
        x = per_target_sample(model, sched, conds, n_samples=256, guidance_weight=0.0, generator=generator(3))
    mean = x.mean(0).numpy()                                      # (3 conditioners, 3)
    np.testing.assert_allclose(mean, 2.0 * conds.numpy().repeat(3, 1), atol=0.25)
    assert np.all(np.diff(mean[:, 0]) > 0.8)                      # ordered as the conditioner


def test_guidance_is_eq_ddpm_score(trained):
    """per_target_sample with weight w equals the reverse chain run by hand with
    eps = (1 + w) eps(x, t, c) - w eps(x, t) on the same noise; and w > 0 moves the sample mean
    away from the unconditional one, along the conditional-minus-unconditional direction."""
    model, sched = trained
    c = torch.tensor([[0.9]])
    w = 2.0
    with torch.inference_mode():
        got = per_target_sample(model, sched, c, n_samples=16, guidance_weight=w, generator=generator(5))
        g = generator(5)
        x = torch.randn((16, 3), generator=g)
        z = torch.randn((sched.n_steps, 16, 3), generator=g)
        a, b, s = sched.reverse_coefficients("beta")
        for t in range(sched.n_steps, 0, -1):
            tt = torch.full((16,), t)
            eps = (1 + w) * model(x, tt, c.repeat(16, 1)) - w * model(x, tt, None)
            x = a[t - 1] * (x - b[t - 1] * eps) + (s[t - 1] * z[t - 1] if t > 1 else 0)
        torch.testing.assert_close(got[:, 0], x)
        m0 = per_target_sample(model, sched, c, n_samples=512, guidance_weight=0.0, generator=generator(6)).mean((0, 1))
        mw = per_target_sample(model, sched, c, n_samples=512, guidance_weight=w, generator=generator(6)).mean((0, 1))
        mu = per_target_sample(model, sched, c, n_samples=512, guidance_weight=-1.0, generator=generator(6)).mean((0, 1))
    # w = -1 is the unconditional model (eps = eps_u): its mean is the data mean, about 0
    assert abs(float(mu.mean())) < 0.5
    assert float((mw - mu).mean()) > float((m0 - mu).mean()) > 0.5


def test_rows_pack_and_association():
    a = np.radians([-30.0, 5.0, 40.0])
    np.testing.assert_allclose(unpack_rows(pack_rows(a, np.array([0.1, 0.5, 0.9])))[0], a)
    idx, ok = associate(a, np.radians([41.0, -29.5, 20.0]), np.radians(3.0))
    assert idx.tolist() == [1, 2, 0] and ok.tolist() == [True, False, True]
    f = recurrent_features(a, np.zeros(3), a - 0.01, np.zeros(3), np.radians([41.0, -29.5, 20.0]), np.ones(3),
                           np.array([1.0, 0.0, 0.5]), np.radians(3.0))
    assert f.shape == (3, 8) and f[1, 4] == 0 and f[1, 6] == 0 and f[0, 6] == 1
    np.testing.assert_allclose(f[:, 2], np.sin(a) - np.sin(a - 0.01))


@pytest.fixture(scope="module")
def params():
    # the rows of the block's subspace estimates (sorted or recurrent); the rows on the cv tracks,
    # the default, are tested in tests/test_history.py
    return load("ci", **{"system.reflectivity_offset_db": 100.0, "clutter.total_power_dbm": -200.0,
                         "ddpm_plus.device": "cpu", "cnn_plus.device": "cpu",
                         "plus.base_tracker": "none"})


@pytest.mark.parametrize("recurrent", [True, False])
def test_pretraining_rows_use_their_own_seeds(params, recurrent):
    p = params.with_overrides(**{"plus.recurrent": recurrent})
    c, x, base = simulate_rows(p, 3, [10000])
    n = p.plus.pretrain_blocks * 3
    assert c.shape == (n, len(FEATURES_RECURRENT if recurrent else FEATURES_SNAPSHOT))
    assert x.shape == (n, 3) and base.shape == (n, 3)
    assert np.isfinite(c).all() and np.all(c[:, 6 if recurrent else 2] >= 0)   # association flag / illumination
    c2, _, _ = simulate_rows(p, 3, [10001])
    assert not np.allclose(c, c2)
    with pytest.raises(ParamsError, match="pretrain_seed"):
        load("ci", **{"plus.pretrain_seed": 0})


@pytest.mark.parametrize("base", ["none", "cv"])     # sorted rows, and the rows on the cv tracks (the default)
@pytest.mark.parametrize("method", ["ddpm_plus", "cnn_plus"])
def test_closed_loop_resumes_bit_identically_and_freezes(params, method, base):
    params = params.with_overrides(**{"plus.base_tracker": base})
    loop = ClosedLoop(params, method, 3, 0)
    assert loop.tracker.keeps_identity is False
    loop.run(14)                                            # past L_train = 12
    buf = io.BytesIO()
    torch.save(loop.state_dict(), buf)
    frozen = [p.detach().clone() for p in loop.tracker.model.parameters()]
    a = loop.run().copy()
    for p0, p1 in zip(frozen, loop.tracker.model.parameters()):
        assert torch.equal(p0, p1)                          # nothing learned in inference
    other = ClosedLoop(params, method, 3, 0)
    buf.seek(0)
    other.load_state_dict(torch.load(buf, weights_only=True))
    b = other.run()
    cols = [c for c in a.columns if not c.startswith("time_")]
    assert a[cols].equals(b[cols])
    assert np.isfinite(a["rsse_angle_deg_assign"]).all()


def test_snapshot_rows_carry_their_rank_in_the_angle_order():
    a = np.radians([-40.0, -3.0, 10.0, 55.0])
    f = snapshot_features(a, np.full(4, 0.5), np.ones(4))
    assert f.shape == (4, len(FEATURES_SNAPSHOT)) and FEATURES_SNAPSHOT[-1] == "rank"
    np.testing.assert_allclose(f[:, -1], [0.125, 0.375, 0.625, 0.875])


@pytest.mark.parametrize("recurrent", [True, False])
def test_rollout_rows_are_the_trackers_own_closed_loop(params, recurrent):
    """The DAgger rows: the tracker's own conditioners, labels the assigned truth of block l+1,
    reproducible from the seeds, and pretrain_rollouts changes the pre-trained model."""
    p = params.with_overrides(**{"plus.recurrent": recurrent})
    tr = DDPMPlusTracker(p, 3, seed=10002, bare=True)
    tr.norm_c.fit(simulate_rows(p, 3, [10000])[0])
    tr.norm_x.fit(np.zeros((2, 3)) + [[0, 0, 0], [1, 1, 1]])
    c, x, base = rollout_rows(tr, [10002])
    n = (p.plus.pretrain_blocks - 1) * 3
    assert c.shape == (n, tr.cond_dim) and x.shape == base.shape == (n, 3)
    assert np.isfinite(c).all() and np.isfinite(x).all()
    angles, _ = unpack_rows(base + x if p.plus.residual else x)   # the labels are true states
    assert np.all(np.abs(angles) <= np.pi / 2)
    tr2 = DDPMPlusTracker(p, 3, seed=10002, bare=True)
    tr2.norm_c, tr2.norm_x = tr.norm_c, tr.norm_x
    c2, x2, _ = rollout_rows(tr2, [10002])
    np.testing.assert_array_equal(c, c2)
    np.testing.assert_array_equal(x, x2)
    plain = build_tracker("ddpm_plus", p, 3, seed=0)
    rolled = build_tracker("ddpm_plus", p.with_overrides(**{"plus.pretrain_rollouts": 1}), 3, seed=0)
    assert rolled.pretrain_info["rows"] == plain.pretrain_info["rows"] + n * p.plus.pretrain_scenes
    assert rolled.pretrain_info["rollout_s"] > 0 == plain.pretrain_info["rollout_s"]
    assert not all(torch.equal(a, b) for a, b in zip(plain.model.parameters(), rolled.model.parameters()))


def test_rehearsal_fills_the_buffer_with_the_same_pretraining_rows_for_every_seed(params):
    p = params.with_overrides(**{"plus.rehearsal_rows": 40})
    a, b = build_tracker("ddpm_plus", p, 3, seed=0), build_tracker("ddpm_plus", p, 3, seed=1)
    assert len(a.buffer) == 40 and len(build_tracker("ddpm_plus", params, 3, seed=0).buffer) == 0
    for x, y in zip(a.buffer.tensors(), b.buffer.tensors()):
        assert torch.equal(x, y)
    (c, x, _), _ = pretraining.pretrain_rows(p, 3)
    rows = {tuple(np.round(r, 5)) for r in c.astype(np.float32)}
    assert all(tuple(np.round(r, 5)) in rows for r in a.buffer.tensors()[0].numpy())
    with pytest.raises(ParamsError, match="rehearsal_rows"):
        load("ci", **{"plus.rehearsal_rows": 10 ** 5})


def test_both_trackers_read_the_one_shared_section(params):
    from rfstudy.core.yamlfile import _schema

    schema = _schema()
    assert not set(schema["plus"]) & (set(schema["ddpm_plus"]) | set(schema["cnn_plus"]))   # one home per key
    cv = params.with_overrides(**{"plus.base_tracker": "cv"})
    p = cv.with_overrides(**{"plus.gate_deg": 1.5, "plus.history_blocks": 2, "plus.validate_echo": False})
    d, c = DDPMPlusTracker(p, 3, seed=0, bare=True), CNNPlusTracker(p, 3, seed=0, bare=True)
    for tr in (d, c):
        assert tr.plus is p.plus and np.isclose(tr.tracks.gate_rad, np.radians(1.5)) and not tr.gate.enabled
        assert tr.cond_dim == d.cond_dim != DDPMPlusTracker(cv, 3, seed=0, bare=True).cond_dim
    with pytest.raises(ParamsError, match=r"ddpm_plus\.gate_deg.*moved to 'plus\.gate_deg'"):
        load("ci", **{"ddpm_plus.gate_deg": 2.0})            # an older profile's key is named anew


def test_rank_prior_is_the_mean_sorted_truth_of_its_own_scenes(params):
    from rfstudy.estimators.features import distance_to_rho, state_bounds
    from rfstudy.sim.scene import Scene

    p = params.with_overrides(**{"plus.prior_scenes": 2})
    got = rank_prior(p, 3)
    rows = []
    for i in range(2):                               # by hand: every block of scenes pretrain_seed + i
        sc = Scene(p, 3, seed=p.plus.pretrain_seed + i)
        for _ in range(p.system.n_blocks):
            t = sc.truth()
            rows.append(pack_rows(t.angles, distance_to_rho(t.distances, **state_bounds(p))))
            sc.advance()
    np.testing.assert_allclose(got, sorted_label_rows(np.concatenate(rows), 3).mean(0), atol=1e-12)
    assert np.all(np.diff(unpack_rows(got)[0]) > 0)                      # in angle order
    assert np.allclose(rank_prior(p.with_overrides(**{"ddpm_plus.lr": 0.5, "cnn_plus.kernel_size": 5}), 3), got)  # model-free
    assert validation_rsse_deg(np.radians([[1.0, 0.0]]), np.radians([[0.0, 1.0]])) == 0.0   # sorted matching
    assert np.isclose(validation_rsse_deg(np.radians([[3.0, 4.0]]), np.zeros((1, 2))), 5.0)


@pytest.mark.parametrize("method", ["ddpm_plus", "cnn_plus"])
def test_the_echo_is_used_only_where_it_beats_the_rank_prior_on_the_training_blocks(params, method):
    """validate_echo: with +100 dB and no clutter the subspace estimates beat the prior on the
    training blocks and the model predicts; in the paper's link budget they do not, and every
    inference prediction is the rank prior (it does not invent targets it cannot see)."""
    n_train = params.system.n_train_blocks
    loud = ClosedLoop(params, method, 3, 0)
    t = loud.run(n_train + 3)
    inf = t[t["phase"] == "inference"]
    assert loud.tracker.gate.use_echo is True and (inf["diag_echo_used"] == 1.0).all()
    assert (inf["diag_validation_rsse_subspace_deg"] < inf["diag_validation_rsse_fallback_deg"]).all()

    quiet_p = load("ci", **{f"{method}.device": "cpu"})            # the paper's link budget and clutter
    quiet = ClosedLoop(quiet_p, method, 3, 0)
    t = quiet.run(n_train + 3)
    inf = t[t["phase"] == "inference"]
    tr = quiet.tracker
    assert tr.gate.use_echo is False and (inf["diag_echo_used"] == 0.0).all()
    assert (inf["diag_validation_rsse_subspace_deg"] >= inf["diag_validation_rsse_fallback_deg"]).all()
    pred = tr.predict()
    assert pred.n_samples == 1
    np.testing.assert_allclose(pred.angles[0], tr.gate.fallback()[0])
    # ci runs are short, the targets barely move: the scene's own training mean is the fallback
    assert tr.gate.fallback_kind == "scene" and (inf["diag_fallback_scene"] == 1.0).all()
    v = np.asarray(tr.gate.val)
    np.testing.assert_allclose(tr.gate.fallback()[0], v[:, 0].mean(0))
    off = ClosedLoop(quiet_p.with_overrides(**{"plus.validate_echo": False}), method, 3, 0)
    off.run(n_train + 1)
    assert off.tracker.gate.use_echo is True                            # validation off: always the model


def _weights(entry) -> dict:
    return {k: v.clone() for k, v in entry["model"].items()}


def test_a_shared_pretrained_model_is_trained_once_and_loaded_bit_for_bit(params, tmp_path, capsys):
    """pretraining.shared_in: the first process that needs a model trains it and writes it under
    the results folder; later ones (another worker, a later notebook, a resumed run) load it with
    the weights bit for bit those of training it here; a damaged file is set aside and trained again."""
    tracker = DDPMPlusTracker(params, 3, seed=0)
    key = pretraining.section_key(params, tracker.section, 3)
    pretraining._MODEL_CACHE.pop(key, None)
    local = pretraining.pretrained(tracker)                      # this process only: no file
    assert not (tmp_path / pretraining.SHARED_DIR).exists()
    pretraining._MODEL_CACHE.pop(key, None)
    with pretraining.shared_in(tmp_path):
        first = pretraining.pretrained(tracker)
    files = sorted((tmp_path / pretraining.SHARED_DIR).glob("*.pt"))
    assert [f.name.split("-")[:2] for f in files] == [["ddpm_plus", "Q3"]]
    for k, v in _weights(local).items():
        assert torch.equal(first["model"][k], v)                 # the same training, bit for bit
    stamp = files[0].stat().st_mtime_ns
    pretraining._MODEL_CACHE.pop(key, None)
    with pretraining.shared_in(tmp_path):
        again = pretraining.pretrained(tracker)
    assert files[0].stat().st_mtime_ns == stamp                  # read, not written again
    assert again["train_s"] == first["train_s"]                  # loaded: a new training has its own time
    for k, v in first["model"].items():
        assert torch.equal(again["model"][k], v)
    for norm in ("norm_c", "norm_x"):
        assert all(torch.equal(again[norm][k], first[norm][k]) for k in ("mean", "std"))
    files[0].write_bytes(b"not a checkpoint")                    # a damaged file
    pretraining._MODEL_CACHE.pop(key, None)
    with pretraining.shared_in(tmp_path):
        mended = pretraining.pretrained(tracker)
    err = capsys.readouterr().err
    assert "unusable" in err and files[0].name in err and "set aside" in err
    assert len(list((tmp_path / pretraining.SHARED_DIR).glob("*.pt.bad-*"))) == 1
    for k, v in first["model"].items():
        assert torch.equal(mended["model"][k], v)
    loaded = DDPMPlusTracker(params, 3, seed=1)                  # another seed loads the same model
    pretraining._MODEL_CACHE.pop(key, None)
    with pretraining.shared_in(tmp_path):
        pretraining.prepare(loaded)
    assert all(torch.equal(a, first["model"][k]) for k, a in loaded.model.state_dict().items())
    assert loaded.pretrain_info["train_s"] == mended["train_s"]


def test_the_shared_model_names_what_its_weights_depend_on(params, tmp_path, monkeypatch):
    """Another torch thread count or force token is another file; RFSTUDY_FORCE=1 shares nothing."""
    tracker = CNNPlusTracker(params, 3, seed=0)
    key = pretraining.section_key(params, tracker.section, 3)
    one = pretraining.shared_identity(tracker, key)
    monkeypatch.setenv("RFSTUDY_FORCE", "token-1")
    assert pretraining.shared_identity(tracker, key) != one
    monkeypatch.setenv("RFSTUDY_FORCE", "1")
    pretraining._MODEL_CACHE.pop(key, None)
    with pretraining.shared_in(tmp_path):
        pretraining.pretrained(tracker)
    assert not (tmp_path / pretraining.SHARED_DIR).exists()
    monkeypatch.delenv("RFSTUDY_FORCE")
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(2 if threads == 1 else 1)
        assert pretraining.shared_identity(tracker, key) != one
    finally:
        torch.set_num_threads(threads)
