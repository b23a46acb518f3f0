"""The learned trackers (rfstudy.trackers.learned): interface, shapes, freezing and checkpoints."""
from __future__ import annotations

import io

import numpy as np
import pytest
import torch

from rfstudy.core.params import load
from rfstudy.sim.scene import simulate_fixed_beams
from rfstudy.trackers import make_tracker
from rfstudy.trackers.base import Prediction
from rfstudy.study import loop
from rfstudy.study.studies import drive, observations
from rfstudy.trackers.learned import CNNTracker, DDPMTracker


pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def setup():
    p = load("ci", **{"system.reflectivity_offset_db": 40.0, "ddpm.device": "cpu", "cnn.device": "cpu"})
    return p, simulate_fixed_beams(p, 14, seed=0)


def run(tracker, blocks):
    return [(st.prediction, tracker.diagnostics()) for _, _, st in loop.run_blocks(tracker, blocks)]


@pytest.mark.parametrize("name", ["ddpm", "cnn"])
def test_state_dict_round_trip_continues_bit_identically(setup, name):
    p, sim = setup
    blocks = list(observations(sim, p, n_train=8))
    a = make_tracker(name, p, 3, seed=4)
    run(a, blocks[:6])
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)
    buf.seek(0)
    b = make_tracker(name, p, 3, seed=99)                         # other seed: everything must come from the state
    b.load_state_dict(torch.load(buf, weights_only=True))
    ra, rb = run(a, blocks[6:]), run(b, blocks[6:])               # training blocks 6, 7 then inference
    for (pa, da), (pb, db) in zip(ra, rb):
        np.testing.assert_array_equal(pa.angles, pb.angles)
        np.testing.assert_array_equal(pa.distances, pb.distances)
        assert da == db


def test_prediction_shapes_identity_and_bounds(setup):
    p, sim = setup
    for cls, k in ((DDPMTracker, p.ddpm.n_samples), (CNNTracker, 1)):
        tr = cls(p, 3, seed=0)
        assert tr.keeps_identity and tr.name in ("ddpm", "cnn")
        out = drive(tr, sim, p, n_train=8)
        pred = out["predictions"][12]
        assert isinstance(pred, Prediction) and pred.angles.shape == (k, 3)
        assert np.all((pred.distances >= p.system.r_min_m) & (pred.distances <= p.system.r_cell_m))
        assert np.all(np.abs(pred.angles) <= np.pi)
        table = out["table"]
        assert len(table) == 13 and set(table.phase) == {"training", "inference"}
        assert table.loc[table.phase == "training", "train_loss"].notna().all()
        assert out["conditioners"].shape == (13, p.vae.latent_dim + 1)
    dd = DDPMTracker(p, 3, seed=0)
    blocks = list(observations(sim, p, n_train=2))
    dd.observe(blocks[0][0])
    assert dd.predict(n_samples=5, guidance_weight=0.0).angles.shape == (5, 3)


def test_cnn_is_frozen_after_training(setup):
    p, sim = setup
    tr = CNNTracker(p, 3, seed=0)
    blocks = list(observations(sim, p, n_train=3))
    run(tr, blocks[:3])
    before = [q.detach().clone() for q in tr.model.parameters()]
    obs, nxt = blocks[5]
    tr.observe(obs)                                               # an inference block
    tr.learn(nxt)                                                 # must not train
    for q0, q1 in zip(before, tr.model.parameters()):
        assert torch.equal(q0, q1)


@pytest.mark.parametrize("kind, dim", [("raw", 2 * 8 * 32), ("beamspace", 8 * 32), ("covariance", 2 * 8 * 8)])
def test_vae_input_size_follows_echo_input(kind, dim):
    """features.echo_input sets the VAE input (2 N_r N, N_r N, 2 N_r N_r)."""
    p = load("ci", **{"system.reflectivity_offset_db": 40.0, "ddpm.device": "cpu", "cnn.device": "cpu", "system.n_rx": 8,
                      "system.n_slots": 32, "features.echo_input": kind})
    sim = simulate_fixed_beams(p, 4, seed=0)
    tr = CNNTracker(p, 3, seed=0)
    assert tr.vae.model.input_dim == dim
    out = drive(tr, sim, p, n_train=2)
    assert out["conditioners"].shape == (3, p.vae.latent_dim + 1) and np.isfinite(out["conditioners"]).all()
    assert len(tr.vae.buffer) == 3
