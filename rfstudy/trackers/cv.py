r"""Beyond the paper: ``cv``, the plain tracker a radar engineer would start from. One
constant-velocity Kalman filter per target in (theta, d) (the KF of
:mod:`rfstudy.trackers.kalman`, :class:`~rfstudy.trackers.kalman.ConstantVelocityKF`) on the
block's detections (``cv.detector``: ESPRIT or MUSIC angles with LS distances, or ``relax``: the
angles and amplitude distances of the angle-Doppler fit on the block's own model,
:func:`rfstudy.estimators.doa.angle_doppler`, which separates by their Doppler targets the receive
array cannot), with:

* **association** (``cv.association``): the optimal one-to-one assignment (Hungarian) of the
  estimates to the predicted tracks, on |delta theta| with a pair kept only inside ``cv.gate_deg``
  (``angle``), or, as Stone Soup's GNN, on the squared Mahalanobis distance of the innovation in
  (theta, d) under the track's innovation covariance S = H P H^T + R with a missed-detection
  hypothesis per track at the chi^2_2 gate of probability ``cv.gate_prob`` (``mahalanobis``:
  :func:`rfstudy.trackers.association.assign` with ``misses``); a track with no estimate coasts
  on its prediction;
* **a largest step** (``cv.max_step_deg``, 0 = none): an assigned estimate farther than this in
  angle from the track's prediction does not update it (the track coasts). The statistical gate
  alone grows with the track's uncertainty (at 300 deg/s² of process noise a track that coasted a
  block accepts an estimate 9 deg away); in the paper's clutter, where two targets within a
  beamwidth give one estimate and a false one takes the other track's place, that jump is how
  tracks are lost (docs/decisions.md, "`cv` in the clutter");
* **restart**: a track that went ``cv.restart_misses`` blocks in a row without an estimate
  restarts on the nearest estimate no track holds, with zero rates of std ``cv.init_rate_std_*``
  (its range kept where the LS distance is the only measurement, as for every other update);
* **the sector's edges** (``cv.reflect_at_edges``): the scene reflects a target at the edges of
  its annular sector (|theta| <= the half width, r_min <= d <= R_cell; the velocity component
  normal to the edge flips), and a constant-velocity prediction carried through an edge is wrong
  by twice the overshoot with the rate of the wrong sign; with the option the time update
  reflects the prediction as the scene does (:func:`rfstudy.trackers.kalman.reflect_states`);
* training blocks corrected with the truth (measurement std ``cv.truth_meas_std_*``), as the
  study's ``kf`` is, so the filter starts inference with each target's rates;
* **range calibration** (``cv.calibration_blocks`` = n > 0): a distance from an amplitude assumes
  the target's reflectivity (decision 7: :math:`|\tilde\beta| = 1`), but each target has its own
  nominal level :math:`\bar a_q` (the scene's log-amplitude AR(1) around
  :math:`20\log_{10}|\tilde\beta_{q,1}|`, about 5.6 dB std over targets, :math:`\rho_A` = 0.995), so
  its amplitude distance is off by the factor :math:`10^{-\bar a_q/40}` in every block. In the
  last n training blocks, where the truth is known, track q measures its level as the median of
  :math:`40\log_{10}(d_q / \hat d_j)` over the blocks' detection j nearest target q in angle
  (within twice ``cv.meas_std_angle_deg``); in inference detection j's distance, given to track q,
  is :math:`\hat d_j\,10^{\bar a_q/40}` clipped to [r_min, R_cell] (in the association's cost
  too, pair by pair), with std ``cv.calibrated_std_distance_m`` (:func:`rfstudy.estimators.doa.reflectivity_level_db`,
  :func:`~rfstudy.estimators.doa.level_of_blocks`, :func:`~rfstudy.estimators.doa.calibrated_distance`).

Track q starts as target q (the training blocks), but restarts and crossings swap identities, so
``cv`` is scored by assignment (``keeps_identity = False``); the by-index RSSE is in the table too
and says how much identity survives.
Its parameters (section ``cv:`` of params/paper.yaml) were tuned on the tuning seeds 100-104 only.
:class:`GenieCVTracker` (``genie_cv``) is the same filter with association by the truth.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from rfstudy.estimators import doa
from rfstudy.trackers.base import Observation, Prediction, Tracker
from rfstudy.trackers.kalman import (_H, _fallback, clipped_prediction, filter_from, filter_state, load_filter_state,
                                     sector_bounds)
from rfstudy.trackers.association import LevelLog, assign, mahalanobis_cost, measured_levels, nis_gate

DETECTORS = ("esprit", "music", "relax")  # cv.detector
ASSOCIATIONS = ("angle", "mahalanobis")   # cv.association


class GatedCVTracker(Tracker):
    """``cv``: gated, associating, restarting constant-velocity tracker (module docstring)."""

    name = "cv"
    keeps_identity = False
    sections = frozenset({"cv"})

    def __init__(self, params, n_targets: int, *, seed: int):
        super().__init__(params, n_targets, seed=seed)
        c, s = params.cv, params.system
        if c.detector not in DETECTORS:
            raise ValueError(f"unknown cv.detector {c.detector!r}; known: {DETECTORS}")
        if c.association not in ASSOCIATIONS:
            raise ValueError(f"unknown cv.association {c.association!r}; known: {ASSOCIATIONS}")
        self.detector = c.detector
        self.association = c.association
        self.kf, self.meas_std, self.truth_std, self.rate_std = filter_from(c, s)
        if c.reflect_at_edges:                                        # cv.reflect_at_edges
            self.kf.bounds = sector_bounds(params)
        self.gate_rad = float(np.radians(c.gate_deg))
        self.gate_nis = nis_gate(c.gate_prob)
        self.restart_misses = int(c.restart_misses)
        self.max_step_rad = float(np.radians(c.max_step_deg))
        self.missed = np.zeros(self.n_targets, dtype=np.int64)
        self.n_restarts = 0
        self._associated = float("nan")
        self.calibration_blocks = int(c.calibration_blocks)               # cv.calibration_blocks
        # the calibration blocks' levels [dB], the last calibration_blocks of them (the shadow of
        # rfstudy.trackers.plus.history adds one in every training block)
        self.levels = LevelLog(self.n_targets, self.calibration_blocks, int(s.n_train_blocks))
        self._range = (float(s.r_min_m), float(s.r_cell_m))
        if self.calibration_blocks > 0:
            self.meas_std = (self.meas_std[0], float(c.calibrated_std_distance_m))

    @property
    def level_db(self) -> np.ndarray:
        """Each track's reflectivity level [dB] (:class:`LevelLog`; 0 dB before any calibration block)."""
        return self.levels.level_db

    def estimates(self, obs: Observation) -> np.ndarray:
        """The block's detections ``(Q, 2)``: (angle [rad], LS distance [m]) of ``cv.detector``, the
        distances not clipped to the cell where they are calibrated (:meth:`calibrated` clips)."""
        est = doa.estimate_targets(obs.echo, obs.transmit, self.n_targets, self.params, method=self.detector,
                                   clip=self.calibration_blocks <= 0)
        return np.stack([est.angles, est.distances], axis=1)           # (Q, 2)

    def observe(self, obs: Observation) -> None:
        if obs.truth is not None and (obs.training or not self.kf.initialised):   # training blocks
            self.train(obs, self.estimates(obs) if self.calibrates(obs) else None)
            return
        self.track(self.estimates(obs), obs)

    def calibrates(self, obs: Observation) -> bool:
        """Whether block ``obs`` is one of the training blocks that measure the tracks' levels."""
        return self.levels.measures(obs)

    def train(self, obs: Observation, z: np.ndarray | None = None) -> None:
        """A training block: the filter corrected with the truth; with the block's detections
        ``z`` ``(Q, 2)``, each track's level measured on them (module docstring)."""
        truth = np.stack([obs.truth.angles, obs.truth.distances], axis=1)
        if z is not None and self.calibrates(obs):
            self.levels.add(self.block_levels(z, truth))
        if not self.kf.initialised:
            self.kf.initialise(truth, self.truth_std, self.rate_std)
        else:
            self.kf.predict()
            self.kf.update(truth, self.truth_std)

    def block_levels(self, z: np.ndarray, truth: np.ndarray) -> np.ndarray:
        """The levels [dB] one block measures ``(Q,)``: of each target (``truth`` ``(Q, 2)``) on the
        detection (``z``, distances not clipped) nearest it in angle within twice
        ``cv.meas_std_angle_deg``, NaN where there is none."""
        return measured_levels(truth, z, 2 * self.meas_std[0])

    def calibrated(self, z: np.ndarray) -> np.ndarray:
        r"""Detections ``z`` ``(M, 2)`` as each track measures them, ``(Q, M, 2)``: the distance
        scaled by the track's level, :math:`\hat d\,10^{\bar a_q/40}` (the identity at 0 dB)."""
        zc = np.broadcast_to(np.asarray(z, dtype=float), (self.n_targets, *np.shape(z))).copy()
        if self.calibration_blocks > 0:
            zc[..., 1] = doa.calibrated_distance(zc[..., 1], self.level_db[:, None], r_min=self._range[0],
                                                 r_max=self._range[1])
        return zc

    def track(self, z: np.ndarray, obs: Observation) -> None:
        """One block on detections ``z`` ``(Q, 2)``: time update, gated association, update, restarts
        (the first block starts the filter on them). What happened stays readable until the next
        block: ``prior`` (x_{l|l-1}, ``(Q, 4)``; None on a start), ``assigned`` (the detection each
        track was given) and ``associated`` (inside the gate), ``restarted`` (Q,) flags."""
        if not self.kf.initialised:                                   # no training block: start on the estimates
            self.start(z, self.meas_std)
            return
        self._new_step()
        self.kf.predict()                                             # x_{l|l-1}
        self.prior = self.kf.x.copy()
        zc = self.calibrated(z)                                       # (Q, M, 2): as track q measures z
        cost, gate, misses = self._association_cost(zc, obs)
        idx, ok = assign(cost, gate, misses=misses)
        if self.max_step_rad > 0:                                     # cv.max_step_deg
            ok &= np.abs(z[idx, 0] - self.kf.x[:, 0]) < self.max_step_rad
        self.assigned, self.associated = idx, ok
        self.measured = zc[np.arange(self.n_targets), idx]            # (Q, 2): each track's detection
        self.kf.update(self.measured, self.meas_std, mask=ok)         # gated x_{l|l}
        self.missed = np.where(ok, 0, self.missed + 1)
        self._associated = float(ok.mean())
        free = np.ones(len(z), bool)
        free[idx[ok]] = False
        for q in np.flatnonzero(self.missed >= self.restart_misses):
            if not free.any():
                break
            cand = np.flatnonzero(free)
            j = cand[np.argmin(np.abs(z[cand, 0] - self.kf.x[q, 0]))]
            self._restart(q, zc[q, j])
            self.restarted[q] = True
            free[j] = False

    def _new_step(self) -> None:
        self.prior = None
        self.assigned = np.zeros(self.n_targets, dtype=int)
        self.measured = np.full((self.n_targets, 2), np.nan)
        self.associated = np.zeros(self.n_targets, dtype=bool)
        self.restarted = np.zeros(self.n_targets, dtype=bool)

    def start(self, z: np.ndarray, meas_std) -> None:
        """Start the filter on ``z`` ``(Q, 2)`` (std ``meas_std``, zero rates of std
        ``cv.init_rate_std_*``), with an empty record of the step (:meth:`track`)."""
        self._new_step()
        self.kf.initialise(z, meas_std, self.rate_std)

    def _association_cost(self, z: np.ndarray, obs: Observation) -> tuple[np.ndarray, float, bool]:
        """What :func:`~rfstudy.trackers.association.assign` solves (``cv.association``; the filter
        holds x_{l|l-1}): the cost (Q_tracks, Q) of giving detection j to predicted track q (``z``
        ``(Q_tracks, Q, 2)``: the detections as each track measures them, :meth:`calibrated`), the
        gate, and whether a track may be missed instead."""
        if self.association == "mahalanobis":
            S = self.kf.innovation_covariance(self.meas_std)
            return mahalanobis_cost(self.kf.x @ _H.T, S, z), self.gate_nis, True
        return np.abs(self.kf.x[:, None, 0] - z[..., 0]), self.gate_rad, False

    def _restart(self, q: int, z) -> None:
        var = np.array([self.meas_std[0] ** 2, self.rate_std[0] ** 2, self.meas_std[1] ** 2, self.rate_std[1] ** 2])
        self.kf.x[q] = [z[0], 0.0, z[1], 0.0]
        self.kf.P[q] = np.diag(var)
        self.missed[q] = 0
        self.n_restarts += 1

    def predict(self) -> Prediction:
        if not self.kf.initialised:
            return _fallback(self.params, self.n_targets)
        return clipped_prediction(self.kf, self.params)

    def diagnostics(self) -> dict[str, float]:
        return {"associated": self._associated, "restarts": float(self.n_restarts)}

    def state_dict(self) -> dict[str, Any]:
        return {**filter_state(self.kf), "missed": torch.from_numpy(self.missed.copy()),
                "n_restarts": self.n_restarts, "associated": self._associated, "levels": self.levels.state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.levels.load(state.get("levels"))
        self.missed = state["missed"].numpy().astype(np.int64).copy()
        self.n_restarts = int(state["n_restarts"])
        self._associated = float(state["associated"])
        load_filter_state(self.kf, state)

class GenieCVTracker(GatedCVTracker):
    """``genie_cv``, a reference, not a method one could field: the ``cv`` filter with association
    by the truth. In every block it is given the block's true state (``uses_truth``), and each
    estimate is assigned (on angle) to a true target, kept within ``cv.gate_deg`` of it; a target
    without one coasts. What a constant-velocity tracker on these estimates attains when it never
    associates wrongly."""

    name = "genie_cv"
    uses_truth = True

    def _association_cost(self, z: np.ndarray, obs: Observation) -> tuple[np.ndarray, float, bool]:
        return np.abs(np.asarray(obs.truth.angles, dtype=float)[:, None] - z[..., 0]), self.gate_rad, False
