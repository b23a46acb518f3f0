"""Benchmarks (i) MUSIC and (ii) ESPRIT as trackers: per-block set estimators with LS distances.

Each block's echo gives Q angles (:func:`rfstudy.estimators.doa.music` / :func:`rfstudy.estimators.doa.esprit`, sorted,
searched inside the sector when ``doa.restrict_to_sector``) and Q distances from the
least-squares amplitudes (docs/decisions.md, decision 7). There is no motion model: the block-l estimate
is the prediction of block l+1. Outputs carry no target identity (``keeps_identity = False``),
so they are scored by the optimal assignment (decision 10). They use no truth, in any block.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from rfstudy.estimators import doa
from rfstudy.trackers.base import Observation, Prediction, Tracker


class _SubspaceTracker(Tracker):
    keeps_identity = False
    method: str = ""
    clutter_suppression: str | None = None    # None = the profile's doa.clutter_suppression

    def __init__(self, params, n_targets: int, *, seed: int):
        super().__init__(params, n_targets, seed=seed)
        if self.n_targets >= params.system.n_rx:
            raise ValueError(f"{self.name} needs Q = {self.n_targets} < N_r = {params.system.n_rx}")
        self._angles: np.ndarray | None = None
        self._distances: np.ndarray | None = None
        self._doa_params = params if self.clutter_suppression is None else \
            params.with_overrides(**{"doa.clutter_suppression": self.clutter_suppression})

    def observe(self, obs: Observation) -> None:
        est = doa.estimate_targets(obs.echo, obs.transmit, self.n_targets, self._doa_params, method=self.method)
        self._angles, self._distances = est.angles, est.distances

    def predict(self) -> Prediction:
        if self._angles is None:
            from rfstudy.trackers.kalman import _fallback

            return _fallback(self.params, self.n_targets)
        return Prediction(self._angles[None].copy(), self._distances[None].copy())

    def state_dict(self) -> dict[str, Any]:
        if self._angles is None:
            return {"observed": False}
        return {"observed": True, "angles": torch.from_numpy(self._angles.copy()),
                "distances": torch.from_numpy(self._distances.copy())}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["observed"]:
            self._angles = state["angles"].numpy().astype(float).copy()
            self._distances = state["distances"].numpy().astype(float).copy()
        else:
            self._angles = self._distances = None


class MusicTracker(_SubspaceTracker):
    """MUSIC angles + LS distances of each block, predicted unchanged for the next block."""

    name = "music"
    method = "music"


class EspritTracker(_SubspaceTracker):
    """ESPRIT (``doa.esprit``: tls | ls) angles + LS distances, predicted unchanged."""

    name = "esprit"
    method = "esprit"


class MusicClutterTracker(MusicTracker):
    """``music_clutter`` (beyond the paper): MUSIC on the echo without its monostatic clutter fit,
    ``doa.clutter_suppression: monostatic`` whatever the profile's (terms and rounds from
    ``doa.monostatic_terms`` / ``doa.monostatic_iterations``), LS distances from the same echo:
    the clutter-aware estimator of notebook 06's regime map (chosen over ``esprit_clutter`` on the
    tuning seeds, docs/decisions.md)."""

    name = "music_clutter"
    clutter_suppression = "monostatic"


class EspritClutterTracker(EspritTracker):
    """``esprit_clutter`` (beyond the paper): :class:`MusicClutterTracker` with ESPRIT's angles."""

    name = "esprit_clutter"
    clutter_suppression = "monostatic"
