"""The VAE echo encoder and its online update (rfstudy.models.vae)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from rfstudy.estimators.features import rms_normalise
from rfstudy.models.vae import OnlineVAE
from rfstudy.core.params import load
from rfstudy.sim.scene import simulate_fixed_beams


pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def echoes():
    p = load("ci", **{"system.reflectivity_offset_db": 40.0})
    sim = simulate_fixed_beams(p, 48, seed=0)
    return p, rms_normalise(sim["echoes"])


def test_elbo_improves_with_online_training(echoes):
    p, rt = echoes
    """The objective of eq:elbo rises on the echoes it is trained on (the replay buffer).

    (On held-out blocks the gain is much smaller: each block's echo is modulated by fresh random
    probing symbols; notebook 02 shows the gap.)"""
    vae = OnlineVAE(p.with_overrides(**{"vae.epochs_per_block": 4}), seed=0)
    train = rt[40 - p.vae.buffer_size:40]                     # what the buffer holds at the end
    before = vae.elbo(train)
    for r in rt[:40]:
        vae.update(r)
    after = vae.elbo(train)
    # per-echo ELBO in nats over 2 N_r N = 512 coordinates; one posterior draw per echo varies it
    # by about a nat, the trained gain is tens of nats
    assert after["elbo"] > before["elbo"] + 20.0
    assert after["log_likelihood"] > before["log_likelihood"]
    assert after["kl"] >= 0.0
    assert len(vae.history) == 40 and np.isfinite(vae.history[-1]["elbo"])
    assert len(vae.buffer) == min(40, p.vae.buffer_size)


def test_latent_is_deterministic_posterior_mean(echoes):
    p, rt = echoes
    vae = OnlineVAE(p, seed=1)
    vae.update(rt[0])
    z1 = vae.encode(rt[3])
    torch.randn(10, generator=vae.generator)                    # move the VAE's generator on
    z2 = vae.encode(rt[3])
    assert z1.shape == (p.vae.latent_dim,)
    np.testing.assert_array_equal(z1, z2)
    np.testing.assert_allclose(vae.encode(rt[2:5])[1], z1, rtol=1e-5, atol=1e-6)
    assert vae.reconstruct(rt[3]).shape == rt[3].shape
    # the same seed gives the same model
    np.testing.assert_array_equal(OnlineVAE(p, seed=1).encode(rt[3]), OnlineVAE(p, seed=1).encode(rt[3]))
    assert not np.array_equal(OnlineVAE(p, seed=2).encode(rt[3]), OnlineVAE(p, seed=1).encode(rt[3]))
