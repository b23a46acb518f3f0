"""MUSIC and ESPRIT as trackers (rfstudy.trackers.subspace)."""
from __future__ import annotations

import numpy as np
import pytest

from rfstudy.estimators import metrics
from rfstudy.sim.array import dft_codebook
from rfstudy.sim.echo import echo, probing_symbols, transmit
from rfstudy.core.params import load
from rfstudy.trackers import METHODS, make_tracker
from rfstudy.trackers.base import Observation, TargetState
from rfstudy.trackers.subspace import EspritTracker, MusicTracker


def _block(P, truth, rng, *, training=False, scale=1.0):
    n = P.system.n_tx
    X = transmit(dft_codebook(n), np.full(n, P.tx_power_w / n), probing_symbols(n, P.system.n_slots, rng))
    gains = scale * 10 ** (P.system.reflectivity_offset_db / 20) * (P.wavelength / (4 * np.pi * truth.distances)) ** 2
    R = echo(X, truth.angles, gains * np.exp(1j * rng.uniform(0, 2 * np.pi, truth.angles.size)),
             rng.uniform(-3000, 3000, truth.angles.size), n_rx=P.system.n_rx,
             slot_duration=P.system.slot_duration_s, noise_power=P.noise_power_w, rng=rng)
    return Observation(block=0, echo=R, transmit=X, beams=np.arange(n), powers=np.full(n, P.tx_power_w / n),
                       training=training, truth=truth if training else None)


@pytest.mark.parametrize("name, cls", [("music", MusicTracker), ("esprit", EspritTracker)])
def test_block_estimate_is_the_next_prediction(name, cls):
    P = load("ci", **{"system.reflectivity_offset_db": 100.0})
    truth = TargetState(np.radians([20.0, -35.0, 5.0]), np.array([22.0, 14.0, 41.0]))
    tr = make_tracker(name, P, 3, seed=0)
    assert isinstance(tr, cls) and not tr.keeps_identity and METHODS[name].endswith(cls.__name__)
    rng = np.random.default_rng(0)
    tr.observe(_block(P, truth, rng, training=True))      # truth is ignored: set estimators
    pred = tr.predict()
    assert pred.angles.shape == (1, 3) and np.all(np.diff(pred.angles[0]) > 0)
    a = metrics.rsse_by_assignment(truth.angles, pred.angles, truth.distances, pred.distances, eta=P.metrics.eta)
    assert a.angle_deg[0] < 0.05 and a.distance_m[0] < 0.5
    assert np.array_equal(tr.predict().angles, pred.angles)   # predict does not change the state
    # state round trip
    other = make_tracker(name, P, 3, seed=1)
    other.load_state_dict(tr.state_dict())
    assert np.array_equal(other.predict().angles, pred.angles)
    assert np.array_equal(other.predict().distances, pred.distances)


@pytest.mark.parametrize("name", ["music", "esprit"])
def test_no_target_energy_still_gives_q_estimates_in_range(name):
    P = load("ci")
    truth = TargetState(np.radians([20.0, -35.0, 5.0]), np.array([22.0, 14.0, 41.0]))
    tr = make_tracker(name, P, 3, seed=0)
    first = tr.predict()                                     # before any observation
    assert first.angles.shape == (1, 3) and np.all(np.isfinite(first.angles))
    tr.observe(_block(P, truth, np.random.default_rng(1), scale=0.0))   # pure noise
    pred = tr.predict()
    assert pred.angles.shape == (1, 3) and np.all(np.isfinite(pred.angles)) and np.all(np.isfinite(pred.distances))
    assert np.all(np.abs(pred.angles) <= P.sector_half_width + 1e-12)
    assert np.all((pred.distances >= P.system.r_min_m) & (pred.distances <= P.system.r_cell_m))
    fresh = make_tracker(name, P, 3, seed=0)
    fresh.load_state_dict(make_tracker(name, P, 3, seed=0).state_dict())
    assert np.array_equal(fresh.predict().angles, first.angles)


def test_too_many_targets_for_the_array_raises():
    P = load("ci")
    with pytest.raises(ValueError):
        make_tracker("music", P, P.system.n_rx, seed=0)


@pytest.mark.parametrize("base", ["music", "esprit"])
def test_the_clutter_methods_are_their_estimator_on_the_echo_without_its_monostatic_clutter_fit(base):
    """``music_clutter`` / ``esprit_clutter`` are MUSIC / ESPRIT with ``doa.clutter_suppression:
    monostatic`` whatever the profile says, and with clutter they find what the plain one misses."""
    P = load("ci", **{"system.reflectivity_offset_db": 100.0})
    truth = TargetState(np.radians([20.0, -35.0, 5.0]), np.array([22.0, 14.0, 41.0]))
    rng = np.random.default_rng(3)
    obs = _block(P, truth, rng)
    n = P.system.n_tx
    patches = np.radians(rng.uniform(-60, 60, 30))
    a = np.exp(1j * np.pi * np.sin(patches)[:, None] * np.arange(n)) / np.sqrt(n)
    clutter = 3e2 * np.abs(obs.echo).max() * (a.T * rng.standard_normal(30)) @ (a.conj() @ obs.transmit)
    obs = Observation(block=0, echo=obs.echo + clutter, transmit=obs.transmit, beams=obs.beams, powers=obs.powers,
                      training=False, truth=None)
    got = {}
    for name, method, params in (("clutter", f"{base}_clutter", P), ("override", base, P.with_overrides(**{"doa.clutter_suppression": "monostatic"})),
                                 ("plain", base, P)):
        tr = make_tracker(method, params, 3, seed=0)
        tr.observe(obs)
        got[name] = tr.predict()
    assert METHODS[f"{base}_clutter"].endswith(f"{base.capitalize()}ClutterTracker")
    assert np.array_equal(got["clutter"].angles, got["override"].angles)
    assert np.array_equal(got["clutter"].distances, got["override"].distances)
    err = {k: np.degrees(np.abs(truth.angles[:, None] - v.angles[0][None, :]).min(1)).max() for k, v in got.items()}
    assert err["clutter"] < 2.0 and err["plain"] > 10.0, err
