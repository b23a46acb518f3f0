"""Trackers: one module per method, all driven by the one closed-loop runner (rfstudy.study.runner).

Adding a method is one new module with a :class:`~rfstudy.trackers.base.Tracker` subclass and
one line in :data:`METHODS`.
"""
from __future__ import annotations

import importlib

# name -> "module:Class"; imported lazily so that loading parameters stays light.
METHODS: dict[str, str] = {
    "ddpm": "rfstudy.trackers.learned:DDPMTracker",
    "cnn": "rfstudy.trackers.learned:CNNTracker",
    "kf": "rfstudy.trackers.kalman:KalmanTracker",
    "cv": "rfstudy.trackers.cv:GatedCVTracker",
    "genie_cv": "rfstudy.trackers.cv:GenieCVTracker",
    "music": "rfstudy.trackers.subspace:MusicTracker",
    "esprit": "rfstudy.trackers.subspace:EspritTracker",
    "music_clutter": "rfstudy.trackers.subspace:MusicClutterTracker",
    "esprit_clutter": "rfstudy.trackers.subspace:EspritClutterTracker",
    "ddpm_plus": "rfstudy.trackers.plus.tracker:DDPMPlusTracker",
    "cnn_plus": "rfstudy.trackers.plus.tracker:CNNPlusTracker",
    "stonesoup_gnn": "rfstudy.trackers.stonesoup:StoneSoupGNNTracker",
    "stonesoup_jpda": "rfstudy.trackers.stonesoup:StoneSoupJPDATracker",
}


def tracker_class(name: str):
    """The Tracker subclass registered under ``name``."""
    try:
        module, cls = METHODS[name].split(":")
    except KeyError:
        raise ValueError(f"unknown method {name!r}; known: {sorted(METHODS)}") from None
    return getattr(importlib.import_module(module), cls)


def make_tracker(name: str, params, n_targets: int, *, seed: int):
    """Build the tracker ``name`` for Q = ``n_targets`` with its own generators from ``seed``."""
    return tracker_class(name)(params, n_targets, seed=seed)
