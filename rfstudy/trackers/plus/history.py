r"""``base_tracker: cv``: the rows of ``ddpm_plus`` / ``cnn_plus`` built on the tracks of a gated
constant-velocity filter, with a window of the track's history (issue: a tracker that integrates
over blocks).

A :class:`CVHistory` runs the ``cv`` filter (:class:`rfstudy.trackers.cv.GatedCVTracker`, section
``cv:``) on the block's detections. In the training blocks two copies run, both started on the
truth of block 0: the one that goes on into inference is corrected with the truth (as ``cv``'s
training blocks are, so the tracks enter inference as ``cv``'s do), and a *shadow* runs on the
detections only and gives the rows, so the rows the model learns from look like those of
inference (lost tracks, swaps and the LS distances' drift included). With
``cv.calibration_blocks`` the shadow's distances are calibrated in every training block with the
levels of the last that-many training blocks so far (those of block 0 on its first), so its rows
carry the calibrated distances the inference rows carry. With ``cv.range_rate: doppler`` a shadow
track that does not yet hold its range rate takes it from the Doppler unwrapped about the true
distances' rate, as the tracks that go on do in their training blocks, so the training rows, like
the inference rows, come from tracks whose distances integrate the Doppler. Row q of block l is
the filter's track q:

* its prediction of block l+1 (:math:`\sin\hat\theta_{l+1|l}`, :math:`\rho(\hat d_{l+1|l})`) and
  its rates (prediction minus the filtered state of block l, in the same units);
* what block l's detections said about it: the innovation of the detection it was given (in
  :math:`\sin\theta` and :math:`\rho`; zero without one), whether that detection was inside the
  gate, the offset of the nearest *other* detection (a crossing target or a clutter return), the
  transmit illumination of the track's direction (was it lit?) and the blocks it went unassociated;
* the predicted angle std of the filter [deg];
* the innovations and association flags of the ``history_blocks`` blocks before (a window that
  never holds the model's own predictions, so there is no exposure bias to fight).

The base row is the filter's prediction; with ``residual: true`` the model learns the correction
to it, and the label of row q is the true target of block l+1 assigned (on angle) to track q.
Where the model has nothing to add it can return the base: ``cv`` itself.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from rfstudy.core.types import Observation, Prediction
from rfstudy.estimators.features import distance_to_rho
from rfstudy.sim.array import illumination
from rfstudy.trackers.cv import GatedCVTracker
from rfstudy.trackers.kalman import clipped_prediction

BASE_TRACKERS = ("none", "cv")   # plus.base_tracker
DISTANCES_FROM = ("model", "base")   # plus.distance_from

#: the coordinates of a row before the window (then du_innovation_k, associated_k for k = 1..W)
FEATURES_HISTORY = ("u", "rho", "du_rate", "drho_rate", "du_innovation", "drho_innovation", "associated",
                    "du_other", "illumination", "missed", "std_deg")


def history_features(window: int) -> tuple[str, ...]:
    """The conditioner's coordinates with a window of ``window`` past blocks."""
    past = tuple(f"{name}_{k}" for k in range(1, int(window) + 1) for name in ("du_innovation", "associated"))
    return FEATURES_HISTORY + past


class CVHistory:
    """The ``cv`` filter's tracks and their recent history as rows (module docstring)."""

    def __init__(self, params, n_targets: int, *, window: int, bounds: dict, seed: int):
        self.params, self.n_targets, self.window, self.bounds = params, int(n_targets), int(window), bounds
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        """Forget every track (a new scene)."""
        self.cv = GatedCVTracker(self.params, self.n_targets, seed=self.seed)       # the tracks that go on
        self.shadow = GatedCVTracker(self.params, self.n_targets, seed=self.seed)   # training blocks' rows
        self.past = np.zeros((self.n_targets, self.window, 2))       # (du_innovation, associated), newest first
        self.detections: np.ndarray | None = None                     # (Q, 2) of the last block
        self.last_prediction: Prediction | None = None

    def observe(self, obs: Observation, V) -> tuple[np.ndarray, np.ndarray]:
        """Block l (``V``: its beam vectors): the detections, the filters' step and the rows of the
        filter that ran on the detections: conditioner ``(Q, 11 + 2W)`` and base ``(Q, 3)``."""
        z = self.detections = self.cv.estimates(obs)
        truth = None if obs.truth is None else np.stack([obs.truth.angles, obs.truth.distances], axis=1)
        if obs.training and truth is not None:
            self.cv.train(obs, z)                    # as cv's training blocks (it uses z only where cv does)
            f = self.shadow
            if f.calibration_blocks > 0:             # the levels of the last calibration_blocks blocks so far
                f.levels.add(f.block_levels(z, truth))
            if f.kf.initialised:
                f.track(z, obs)
                if f.uses_doppler:                   # the lock the tracks that go on have from the truth
                    own = np.abs(f.kf.x[:, 0] - truth[:, 0]) < 2 * f.meas_std[0]   # track q still on target q
                    f.truth_doppler_update(z, truth, tracks=~f.locked(f.kf.P) & own)
            else:
                f.start(truth, f.truth_std)
            f.remember_truth(truth)
        else:
            f = self.cv
            if not f.kf.initialised and truth is not None:
                f.start(truth, f.truth_std)
            else:
                f.track(z, obs)
        self.last_prediction = clipped_prediction(f.kf, self.params)
        return self._rows(f, z, self.last_prediction, V, obs.powers)

    def prediction(self) -> Prediction:
        """The prediction of block l+1 the last rows were built on (one sample)."""
        return self.last_prediction

    def _rows(self, cv: GatedCVTracker, z, pred: Prediction, V, powers) -> tuple[np.ndarray, np.ndarray]:
        """Conditioner and base rows of filter ``cv`` after its step on detections ``z`` (``pred``:
        its prediction of block l+1); moves the window on one block."""
        theta_p, d_p = pred.angles[0], pred.distances[0]
        rho_p = distance_to_rho(d_p, **self.bounds)
        theta_f = cv.kf.x[:, 0]
        rho_f = distance_to_rho(np.clip(cv.kf.x[:, 2], self.bounds["d_min"], self.bounds["d_max"]), **self.bounds)
        u_p, u_f = np.sin(theta_p), np.sin(theta_f)
        ok = cv.associated & ~cv.restarted
        if cv.prior is None:
            du_i = drho_i = np.zeros(self.n_targets)
        else:
            zi = cv.measured                          # each track's detection, its distance calibrated
            rho_prior = distance_to_rho(np.clip(cv.prior[:, 2], self.bounds["d_min"], self.bounds["d_max"]), **self.bounds)
            du_i = np.where(ok, np.sin(zi[:, 0]) - np.sin(cv.prior[:, 0]), 0.0)
            drho_i = np.where(ok, distance_to_rho(zi[:, 1], **self.bounds) - rho_prior, 0.0)
        # the nearest detection other than the one the track holds (signed, in sin theta)
        off = np.sin(z[None, :, 0]) - u_f[:, None]                       # (Q, Q)
        held = np.zeros_like(off, dtype=bool)
        held[np.arange(self.n_targets), cv.assigned] = ok
        off = np.where(held, np.inf, off)
        du_o = np.clip(off[np.arange(self.n_targets), np.argmin(np.abs(off), axis=1)], -0.5, 0.5)
        _, P = cv.kf.predicted()
        std_deg = np.degrees(np.sqrt(P[:, 0, 0]))
        lit = illumination(theta_f, V, powers, self.params.tx_power_w)
        missed = cv.missed / max(cv.restart_misses, 1)
        c = np.column_stack([u_p, rho_p, u_p - u_f, rho_p - rho_f, du_i, drho_i, ok.astype(float), du_o, lit,
                             missed, std_deg, self.past.reshape(self.n_targets, -1)])
        if self.window:
            self.past = np.concatenate([np.stack([du_i, ok.astype(float)], axis=1)[:, None], self.past[:, :-1]], axis=1)
        base = np.stack([u_p, np.cos(theta_p), rho_p], axis=1)
        return c, base

    def state_dict(self) -> dict[str, Any]:
        return {"cv": self.cv.state_dict(), "shadow": self.shadow.state_dict(),   # the shadow's levels in its own
                "past": torch.from_numpy(self.past.copy())}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.cv.load_state_dict(state["cv"])
        self.shadow.load_state_dict(state["shadow"])
        self.past = state["past"].numpy().copy()
