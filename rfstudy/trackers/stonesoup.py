r"""Detect-then-track baselines on Stone Soup: GNN (2-D assignment) and JPDA (beyond the paper).

What a radar engineer would run on the study's echoes: per block, the subspace estimator's Q
detections (``stonesoup.detector``: MUSIC or ESPRIT angles with LS distances, or ``relax``, the
angle-Doppler fit of :func:`rfstudy.estimators.doa.angle_doppler`;
:func:`rfstudy.estimators.doa.estimate_targets`), associated to the tracks with gating, tentative tracks
confirmed M-of-N, tracks deleted when they go unupdated. Every piece is a Stone Soup component:

* motion: ``CombinedLinearGaussianTransitionModel`` of two ``ConstantVelocity`` models, in
  (theta, d) (``stonesoup.coordinates: polar``) or in Cartesian (x, y) with x along the array
  broadside (``cartesian``); the continuous white-acceleration spectral density is
  :math:`q = \sigma_a^2 T` so that the velocity variance gained per block is
  :math:`\sigma_a^2 T^2`, as in the KF's piecewise-constant model; with
  ``stonesoup.reflect_at_edges`` (polar only) the prediction is reflected at the sector's edges as
  the scene reflects its targets (:func:`reflecting_transition`, a Stone Soup transition model
  for its ``ExtendedKalmanPredictor``);
* measurement: ``LinearGaussian`` on (theta, d) (``KalmanUpdater``) or ``CartesianToBearingRange``
  (``ExtendedKalmanUpdater`` / ``UnscentedKalmanUpdater``, ``stonesoup.updater``), with
  :math:`\mathbf R = \mathrm{diag}(\sigma_\theta^2, \sigma_d^2)` from
  ``stonesoup.meas_std_angle_deg`` / ``meas_std_distance_m`` (by default the KF's values, so the
  two differ by association only);
* association: ``GNNWith2DAssignment`` over a ``DistanceHypothesiser`` (Mahalanobis) behind a
  ``DistanceGater`` at :math:`\sqrt{\chi^2_{2}(P_G)}` (``stonesoup.gate_prob``) and, where
  ``stonesoup.max_step_deg`` > 0, a second ``DistanceGater`` on the angle alone (``Euclidean`` on
  the measurement's first component: a detection farther than that from the track's predicted
  angle is not a hypothesis; ``cv.max_step_deg``, docs/decisions.md), or ``JPDAwithEHM``
  (exact JPDA marginals, efficient hypothesis management) over a ``PDAHypothesiser`` with
  :math:`P_D` = ``stonesoup.prob_detect``, :math:`P_G` = ``gate_prob`` and clutter density
  :math:`\lambda = Q(1-P_D)/V` (the estimator always returns Q points; those that are not
  targets are false; V = sector width [rad] x (R_cell - r_min) [m]); the JPDA posterior is the
  moment-matched mixture (``gm_reduce_single``);
* initiation: ``MultiMeasurementInitiator`` on the detections no track used (JPDA: no track
  gated), its tentative tracks associated by GNN and confirmed with M = ``confirm_m`` updates
  within their first N = ``confirm_n`` blocks (:class:`MofNDeleter` drops the rest);
* deletion: ``UpdateTimeStepsDeleter``: a confirmed track with no detection in its last
  ``delete_misses`` blocks is deleted; and, where ``stonesoup.duplicate_blocks`` = n > 0, of two
  confirmed tracks whose positions (theta, d) agree in each of their last n blocks (the squared
  Mahalanobis distance of the difference under the sum of the two covariances below
  :math:`\chi^2_2` at ``stonesoup.duplicate_gate_prob``) one is deleted, the one no output owns,
  or else the less certain where a track no output owns is there for its output to adopt
  (:func:`duplicate_tracks`). This is the remedy for JPDA's track coalescence: two tracks that
  share the same detections are pulled onto one target and neither goes unupdated, so the
  time-based deleter never frees the output that lost its target, while the target's new track
  reaches no output.

Training blocks (l < L_train), as the KF: the first block starts one track per target from the
truth (measurement std ``truth_meas_std_*``, rates with prior std ``init_rate_std_*``, or speed
``init_speed_std_mps`` in Cartesian), and every training block corrects track q with target q's
true state; no association. Inference blocks: detections only.

**Range calibration** (``stonesoup.calibration_blocks`` = n > 0, as ``cv.calibration_blocks``):
in the last n training blocks output q measures target q's reflectivity level on the detection
nearest it in angle (within twice ``meas_std_angle_deg``;
:func:`rfstudy.estimators.doa.reflectivity_level_db`, median over the blocks); in inference the
track an output owns sees every detection with its amplitude distance scaled by that output's
level (:func:`~rfstudy.estimators.doa.calibrated_distance`) and measurement std
``calibrated_std_distance_m``, pair by pair as ``cv``'s tracks do (:func:`calibrating_hypothesiser`
around the gated hypothesiser, so in the association's costs too); tracks no output owns, and the
initiator, see the plain amplitude distances.

**Identity** (``keeps_identity``, scored by index): output q is the track target q had at the end
of training, while that track lives. **When it dies** (deleted), output q holds that track's last
prediction (its predicted state for the block after its deletion), until a confirmed track that
no other target owns exists; then the orphans adopt such tracks by the optimal assignment under
eq:per-target-loss-split (``metrics.eta``) between the held outputs and the tracks' states. Tracks
nobody owns (e.g. on clutter) do not reach the outputs. The outputs are clipped into the sector
and [r_min, R_cell], as the KF's are.

``stonesoup.jpda_max_q``: above this Q (0 = no limit) ``stonesoup_jpda`` associates by GNN
instead, says so in its ``diag_ss_jpda`` column (0), and keeps running.

Determinism: Stone Soup keys tracks and detections in sets (hashed by object id); the tracker
passes ordered sets and re-sorts the initiator's tentative tracks, so a run and its resumption
from a checkpoint give the same numbers bit for bit. Track histories are trimmed to what the
deleters read; :meth:`state_dict` stores them as tensors (state vectors, covariances, kind,
timestamps in microseconds).
"""
from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any, ClassVar

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from rfstudy.estimators import doa
from rfstudy.trackers.association import LevelLog, measured_levels, nis_gate
from rfstudy.trackers.base import Observation, Prediction, Tracker

COORDINATES = ("polar", "cartesian")
UPDATERS = ("extended", "unscented")
DETECTORS = ("music", "esprit", "relax")
_EPOCH = datetime(2000, 1, 1)
_BIG = 1e12            # "missed" cost of an ungated GNN: every track takes a detection if one is left


def _stamp(block: int, dt: float) -> datetime:
    return _EPOCH + timedelta(seconds=block * dt)


def _us(ts: datetime) -> int:
    d = ts - _EPOCH
    return (d.days * 86400 + d.seconds) * 1_000_000 + d.microseconds


def mofn_deleter(m: int, n: int):
    """A Stone Soup ``Deleter`` for tentative tracks: delete one that has N states and fewer than M
    updates (the initiator confirms a track as soon as it has M)."""
    from stonesoup.base import Property
    from stonesoup.deleter.base import Deleter
    from stonesoup.types.update import Update

    class MofNDeleter(Deleter):
        min_updates: int = Property(doc="M")
        window: int = Property(doc="N")

        def check_for_deletion(self, track, **kwargs):
            updates = sum(1 for s in track if isinstance(s, Update) and s.hypothesis)
            return len(track) >= self.window and updates < self.min_updates

    return MofNDeleter(min_updates=int(m), window=int(n))


def calibrating_hypothesiser(inner, calibrate):
    """A Stone Soup ``Hypothesiser`` that gives ``inner`` each track's own view of the detections
    (``stonesoup.calibration_blocks``): ``calibrate(track, detections)`` returns them as that track
    measures them (its level applied to their amplitude distances), or None to leave them as they
    are. A calibrated copy equals (and hashes as) its original, so the associators' one detection
    per track and the initiator's unused detections count originals, whichever copy a track used."""
    from stonesoup.base import Property
    from stonesoup.hypothesiser.base import Hypothesiser

    class CalibratingHypothesiser(Hypothesiser):
        hypothesiser: Hypothesiser = Property(doc="the hypothesiser on the calibrated detections")
        calibrate: object = Property(doc="(track, detections) -> the track's detections, or None")

        def hypothesise(self, track, detections, timestamp, **kwargs):
            own = self.calibrate(track, detections)
            return self.hypothesiser.hypothesise(track, detections if own is None else own, timestamp, **kwargs)

    return CalibratingHypothesiser(hypothesiser=inner, calibrate=calibrate)


def calibrated_detection(original, value, model):
    """A copy of Stone Soup detection ``original`` with state ``value`` (2, 1) and measurement
    model ``model`` that compares and hashes as the original (:func:`calibrating_hypothesiser`)."""
    from stonesoup.base import Property
    from stonesoup.types.detection import Detection

    global _CalibratedDetection
    if _CalibratedDetection is None:
        class CalibratedDetection(Detection):
            original: Detection = Property(default=None, doc="the detection this is a view of")

            def __eq__(self, other):
                return self.original is getattr(other, "original", other)

            def __hash__(self):
                return hash(self.original)

        _CalibratedDetection = CalibratedDetection
    return _CalibratedDetection(value, timestamp=original.timestamp, measurement_model=model,
                                metadata=original.metadata, original=original)


_CalibratedDetection = None


def reflecting_transition(base, bounds):
    """A Stone Soup transition model: ``base`` (linear, state (theta, theta_dot, d, d_dot)) followed
    by the reflection at the sector's edges of :func:`rfstudy.trackers.kalman.reflect_states`
    (``stonesoup.reflect_at_edges``),
    for Stone Soup's ``ExtendedKalmanPredictor``: ``function`` reflects the predicted means (every
    column of a ``StateVectors``), ``jacobian`` is the reflection's Jacobian times the base matrix,
    ``covar`` the base's process noise."""
    from stonesoup.base import Property
    from stonesoup.models.base import TimeVariantModel
    from stonesoup.models.transition.nonlinear import GaussianTransitionModel
    from rfstudy.trackers.kalman import reflect_states

    class ReflectingTransition(GaussianTransitionModel, TimeVariantModel):
        base_model: Any = Property(doc="the linear transition model reflected")
        edges: tuple = Property(doc="(theta_lo, theta_hi, d_lo, d_hi)")

        @property
        def ndim_state(self):
            return self.base_model.ndim_state

        def function(self, state, noise=False, **kwargs):
            sv = self.base_model.function(state, noise=noise, **kwargs)
            xr, _ = reflect_states(np.asarray(sv, dtype=float).T, self.edges)
            return type(sv)(xr.T)

        def jacobian(self, state, **kwargs):
            F = self.base_model.matrix(**kwargs)
            _, J = reflect_states((F @ np.asarray(state.state_vector, dtype=float)).T, self.edges)
            return J[0] @ F

        def covar(self, **kwargs):
            return self.base_model.covar(**kwargs)

    return ReflectingTransition(base_model=base, edges=tuple(float(b) for b in bounds))


def duplicate_tracks(x, P, owned, gate: float) -> list[int]:
    """Which tracks to delete as duplicates: ``x`` (T, n, 2) the positions of T tracks in their last n
    blocks (the same blocks), ``P`` (T, n, 2, 2) their covariances, ``owned`` (T,) whether an output
    owns the track. Tracks i, j are duplicates when the squared Mahalanobis distance of
    x_i - x_j under P_i + P_j is below ``gate`` in each of the n blocks (a track-to-track test
    without the cross-covariance). Of a pair with a track no output owns, that track is deleted;
    of a pair of owned tracks, the one with the larger determinant of its last covariance (the
    later one on a tie), but only while a track no output owns is left for its output to adopt:
    two targets that are close keep both tracks. Pairs are taken in order, a deleted track is out
    of later pairs. Returns the deleted tracks' indices."""
    x, P, owned = np.asarray(x, dtype=float), np.asarray(P, dtype=float), np.asarray(owned, dtype=bool)
    n_tracks = len(x)
    if n_tracks < 2:
        return []
    i, j = np.triu_indices(n_tracks, 1)
    diff = x[i] - x[j]                                          # (pairs, n, 2)
    d2 = np.einsum("pna,pnab,pnb->pn", diff, np.linalg.inv(P[i] + P[j]), diff)
    pairs = [(int(a), int(b)) for a, b, ok in zip(i, j, np.all(d2 < gate, axis=1)) if ok]
    det = np.linalg.det(P[:, -1])
    gone: set[int] = set()

    def less_certain(a: int, b: int) -> int:
        if owned[a] != owned[b]:                # the one no output owns
            return b if owned[a] else a
        return a if det[a] > det[b] else b

    for a, b in pairs:                          # pairs with a track no output owns first
        if a not in gone and b not in gone and not (owned[a] and owned[b]):
            gone.add(less_certain(a, b))
    spare = int(np.sum(~owned)) - len(gone)     # unowned tracks left for the outputs to adopt
    for a, b in pairs:
        if spare > 0 and a not in gone and b not in gone:
            gone.add(less_certain(a, b))
            spare -= 1
    return sorted(gone)


class _StoneSoupTracker(Tracker):
    keeps_identity = True
    association: ClassVar[str] = ""
    sections: ClassVar[frozenset[str]] = frozenset({"stonesoup"})   # beyond the common sections

    def __init__(self, params, n_targets: int, *, seed: int):
        super().__init__(params, n_targets, seed=seed)
        from ordered_set import OrderedSet
        from stonesoup.dataassociator.neighbour import GNNWith2DAssignment
        from stonesoup.dataassociator.probability import JPDAwithEHM
        from stonesoup.deleter.time import UpdateTimeStepsDeleter
        from stonesoup.gater.distance import DistanceGater
        from stonesoup.hypothesiser.distance import DistanceHypothesiser
        from stonesoup.hypothesiser.probability import PDAHypothesiser
        from stonesoup.initiator.simple import MultiMeasurementInitiator, SimpleMeasurementInitiator
        from stonesoup.measures import Euclidean, Mahalanobis
        from stonesoup.models.measurement.linear import LinearGaussian
        from stonesoup.models.measurement.nonlinear import CartesianToBearingRange
        from stonesoup.models.transition.linear import (CombinedLinearGaussianTransitionModel,
                                                        ConstantVelocity)
        from stonesoup.predictor.kalman import KalmanPredictor
        from stonesoup.types.state import GaussianState
        from stonesoup.updater.kalman import (ExtendedKalmanUpdater, KalmanUpdater,
                                              UnscentedKalmanUpdater)

        self._OrderedSet = OrderedSet
        ss, s = params.stonesoup, params.system
        if self.n_targets >= s.n_rx:
            raise ValueError(f"{self.name} needs Q = {self.n_targets} < N_r = {s.n_rx}")
        self.dt = float(s.n_slots * s.slot_duration_s)
        self.coordinates = str(ss.coordinates)
        self.detector = str(ss.detector)
        self.eta = float(params.metrics.eta)
        self.jpda = self.association == "jpda" and (ss.jpda_max_q == 0 or self.n_targets <= ss.jpda_max_q)
        T = self.dt
        std = np.array([np.radians(ss.meas_std_angle_deg), ss.meas_std_distance_m])
        tstd = np.array([np.radians(ss.truth_meas_std_angle_deg), ss.truth_meas_std_distance_m])
        if self.coordinates == "polar":
            qa, qd = np.radians(ss.accel_std_angle_deg_s2) ** 2 * T, ss.accel_std_distance_mps2 ** 2 * T
            rates = (np.radians(ss.init_rate_std_angle_deg_s), ss.init_rate_std_distance_mps)
            self.meas_model = LinearGaussian(ndim_state=4, mapping=(0, 2), noise_covar=np.diag(std ** 2))
            self.truth_model = LinearGaussian(ndim_state=4, mapping=(0, 2), noise_covar=np.diag(tstd ** 2))
            updater = KalmanUpdater(self.meas_model)
        else:
            qa = qd = ss.accel_std_xy_mps2 ** 2 * T
            rates = (ss.init_speed_std_mps, ss.init_speed_std_mps)
            self.meas_model = CartesianToBearingRange(ndim_state=4, mapping=(0, 2),
                                                      noise_covar=np.diag(std ** 2))
            self.truth_model = CartesianToBearingRange(ndim_state=4, mapping=(0, 2),
                                                       noise_covar=np.diag(tstd ** 2))
            updater = (ExtendedKalmanUpdater if ss.updater == "extended" else UnscentedKalmanUpdater)(self.meas_model)
        self.transition = CombinedLinearGaussianTransitionModel([ConstantVelocity(qa), ConstantVelocity(qd)])
        self.predictor = KalmanPredictor(self.transition)
        if ss.reflect_at_edges:                 # stonesoup.reflect_at_edges: as cv.reflect_at_edges
            from stonesoup.predictor.kalman import ExtendedKalmanPredictor

            from rfstudy.trackers.kalman import sector_bounds
            self.transition = reflecting_transition(self.transition, sector_bounds(params))
            self.predictor = ExtendedKalmanPredictor(self.transition)
        self.updater = updater
        prior = GaussianState(np.zeros((4, 1)), np.diag([0.0, rates[0] ** 2, 0.0, rates[1] ** 2]))
        self.truth_initiator = SimpleMeasurementInitiator(prior, self.truth_model)
        gate = float(np.sqrt(nis_gate(ss.gate_prob)))        # Stone Soup gates on the distance, not its square
        self.gate = gate
        dist = DistanceHypothesiser(self.predictor, updater, measure=Mahalanobis(),
                                    missed_distance=gate if np.isfinite(gate) else _BIG)
        gated = DistanceGater(dist, measure=Mahalanobis(), gate_threshold=gate)
        if ss.max_step_deg > 0:                 # stonesoup.max_step_deg: and within this angle of the prediction
            gated = DistanceGater(gated, measure=Euclidean(mapping=(0,)), gate_threshold=float(np.radians(ss.max_step_deg)))
        self.calibration_blocks = int(ss.calibration_blocks)       # stonesoup.calibration_blocks
        own = self._own_detections
        self.gnn = GNNWith2DAssignment(calibrating_hypothesiser(gated, own) if self.calibration_blocks > 0 else gated)
        if self.jpda:
            volume = 2.0 * params.sector_half_width * (s.r_cell_m - s.r_min_m)
            density = self.n_targets * (1.0 - ss.prob_detect) / volume
            pda = PDAHypothesiser(self.predictor, updater, clutter_spatial_density=density, prob_detect=ss.prob_detect,
                                  prob_gate=min(ss.gate_prob, 1.0 - 1e-12))
            self.associator = JPDAwithEHM(calibrating_hypothesiser(pda, own) if self.calibration_blocks > 0 else pda)
        else:
            self.associator = self.gnn
        self.deleter = UpdateTimeStepsDeleter(time_steps_since_update=int(ss.delete_misses))
        self.initiator = MultiMeasurementInitiator(
            prior_state=prior, measurement_model=self.meas_model,
            deleter=mofn_deleter(ss.confirm_m, ss.confirm_n), data_associator=self.gnn,
            updater=updater, min_points=int(ss.confirm_m))
        self.initiator.holding_tracks = OrderedSet()
        self.dup_blocks = int(ss.duplicate_blocks)       # stonesoup.duplicate_blocks (0: no test)
        self.dup_gate = nis_gate(ss.duplicate_gate_prob)
        self.keep = max(int(ss.delete_misses), int(ss.confirm_n), self.dup_blocks) + 1   # states a track keeps
        self.tracks: list = []                 # confirmed tracks, deterministic order
        self.owner: list = [None] * self.n_targets   # track of target q, or None (orphan)
        self.held = np.zeros((self.n_targets, 2))   # output (theta, d) of an orphan
        self.block = -1                        # last observed block
        self.n_associated = 0                  # diagnostics: detections used by tracks this block
        self.levels = LevelLog(self.n_targets, self.calibration_blocks, int(s.n_train_blocks))   # the levels [dB]; output q's: level_db
        self._cal_gate = 2.0 * float(std[0])
        cstd = np.array([std[0], ss.calibrated_std_distance_m])
        self.cal_model = (LinearGaussian(ndim_state=4, mapping=(0, 2), noise_covar=np.diag(cstd ** 2))
                          if self.coordinates == "polar" else
                          CartesianToBearingRange(ndim_state=4, mapping=(0, 2), noise_covar=np.diag(cstd ** 2)))

    # -- conversions ---------------------------------------------------------------------------
    def _detection(self, z, ts, model, **metadata):
        from stonesoup.types.angle import Bearing
        from stonesoup.types.detection import Detection

        th = Bearing(float(z[0])) if self.coordinates == "cartesian" else float(z[0])
        return Detection(np.array([[th], [float(z[1])]], dtype=object if self.coordinates == "cartesian"
                                  else float), timestamp=ts, measurement_model=model, metadata=metadata)

    def _polar(self, sv) -> tuple[float, float]:
        """(theta, d) of a state vector."""
        sv = np.asarray(sv, dtype=float).ravel()
        if self.coordinates == "polar":
            return float(sv[0]), float(sv[2])
        return float(np.arctan2(sv[2], sv[0])), float(np.hypot(sv[0], sv[2]))

    def _predicted(self, track, ts) -> tuple[float, float]:
        return self._polar(self.predictor.predict(track.state, timestamp=ts).state_vector)

    def _trim(self, track) -> None:
        if len(track) > self.keep:
            del track[: len(track) - self.keep]

    @staticmethod
    def _order_key(track):
        first = track[0]
        return (first.timestamp, tuple(np.asarray(first.state_vector, dtype=float).ravel()))

    # -- the tracker ---------------------------------------------------------------------------
    def observe(self, obs: Observation) -> None:
        from stonesoup.types.detection import Detection  # noqa: F401 (import cost paid once)
        from stonesoup.types.hypothesis import SingleHypothesis

        ts = _stamp(obs.block, self.dt)
        self.block = int(obs.block)
        if obs.truth is not None:                       # training: truth, no association
            z = np.stack([obs.truth.angles, obs.truth.distances], axis=1)
            if self.levels.measures(obs):
                est = doa.estimate_targets(obs.echo, obs.transmit, self.n_targets, self.params, method=self.detector,
                                           clip=False)
                self.levels.add(measured_levels(z, np.stack([est.angles, est.distances], axis=1), self._cal_gate))
            if not self.tracks:
                self.tracks = [next(iter(self.truth_initiator.initiate(
                    {self._detection(zq, ts, self.truth_model)}, ts))) for zq in z]
                self.owner = list(self.tracks)
            else:
                for q, track in enumerate(self.owner):
                    pred = self.predictor.predict(track.state, timestamp=ts)
                    track.append(self.updater.update(
                        SingleHypothesis(pred, self._detection(z[q], ts, self.truth_model))))
                    self._trim(track)
            self.n_associated = 0
            return
        est = doa.estimate_targets(obs.echo, obs.transmit, self.n_targets, self.params, method=self.detector,
                                   clip=self.calibration_blocks <= 0)
        self.update_with_detections(obs.block, np.stack([est.angles, est.distances], axis=1))

    def update_with_detections(self, block: int, z) -> None:
        """One inference block of detect-then-track on detections ``z`` (n, 2) = (theta [rad], d [m]):
        associate (gated), update, delete, initiate M-of-N, hand orphaned outputs to new tracks."""
        from stonesoup.functions import gm_reduce_single
        from stonesoup.types.array import StateVectors
        from stonesoup.types.update import GaussianStateUpdate

        OrderedSet = self._OrderedSet
        ts = _stamp(block, self.dt)
        self.block = int(block)
        z = np.asarray(z, dtype=float)
        if self.calibration_blocks > 0:      # the plain distances clipped; each owned track sees its own
            s = self.params.system
            dets = OrderedSet(self._detection((zk[0], np.clip(zk[1], s.r_min_m, s.r_cell_m)), ts, self.meas_model,
                                              amplitude_distance=float(zk[1])) for zk in z)
        else:
            dets = OrderedSet(self._detection(zk, ts, self.meas_model) for zk in z)
        used = OrderedSet()
        if self.tracks:
            assoc = self.associator.associate(OrderedSet(self.tracks), dets, ts)
            for track in self.tracks:
                hyp = assoc[track]
                if not self.jpda:
                    if hyp:
                        track.append(self.updater.update(hyp))
                        used.add(hyp.measurement)
                    else:
                        track.append(hyp.prediction)
                    continue
                if not any(h for h in hyp):   # only the missed-detection hypothesis (a
                    track.append(hyp[0].prediction)   # MultipleHypothesis is truthy when non-empty)
                    continue
                posts, weights = [], []
                for h in hyp:
                    if h:
                        posts.append(self.updater.update(h))
                        used.add(h.measurement)
                    else:
                        posts.append(h.prediction)
                    weights.append(h.probability)
                means = StateVectors([p.state_vector for p in posts])
                covars = np.stack([p.covar for p in posts], axis=2)
                mean, covar = gm_reduce_single(means, covars, np.asarray(weights))
                track.append(GaussianStateUpdate(mean, covar, hyp, ts))
        self.n_associated = len(used)
        # deletion of confirmed tracks; an orphaned output holds its track's last prediction
        dead = self.deleter.delete_tracks(OrderedSet(self.tracks))
        dead |= self._duplicates([t for t in self.tracks if t not in dead])
        nxt = _stamp(block + 1, self.dt)
        for q, track in enumerate(self.owner):
            if track is not None and track in dead:
                self.held[q] = self._predicted(track, nxt)
                self.owner[q] = None
        self.tracks = [t for t in self.tracks if t not in dead]
        # M-of-N initiation from the detections nobody used
        new = self.initiator.initiate(dets - used, ts)
        self.initiator.holding_tracks = OrderedSet(sorted(self.initiator.holding_tracks, key=self._order_key))
        self.tracks.extend(sorted(new, key=self._order_key))
        for track in self.tracks:
            self._trim(track)
        self._adopt()

    def _own_detections(self, track, detections):
        """The detections as ``track`` measures them (:func:`calibrating_hypothesiser`): with the
        level of the output that owns it, or None (no output owns it: the plain detections)."""
        q = next((k for k, t in enumerate(self.owner) if t is track), None)
        if q is None or not detections:
            return None
        s, out = self.params.system, []
        for det in detections:
            d = doa.calibrated_distance(det.metadata["amplitude_distance"], self.level_db[q], r_min=s.r_min_m,
                                        r_max=s.r_cell_m)
            value = self._detection((float(det.state_vector[0]), float(d)), det.timestamp, self.cal_model).state_vector
            out.append(calibrated_detection(det, value, self.cal_model))
        return self._OrderedSet(out)

    def _duplicates(self, tracks) -> set:
        """The confirmed tracks to delete as duplicates (``stonesoup.duplicate_blocks``): tracks with
        states in the same last n blocks, tested by :func:`duplicate_tracks`."""
        n = self.dup_blocks
        if n <= 0:
            return set()
        ts = [_stamp(self.block - n + 1 + k, self.dt) for k in range(n)]
        cand = [t for t in tracks if len(t) >= n and [s.timestamp for s in t[-n:]] == ts]
        if len(cand) < 2:
            return set()
        pos = [0, 2]                        # (theta, d) in polar, (x, y) in Cartesian
        x = np.array([[np.asarray(s.state_vector, dtype=float).ravel()[pos] for s in t[-n:]] for t in cand])
        P = np.array([[np.asarray(s.covar, dtype=float)[np.ix_(pos, pos)] for s in t[-n:]] for t in cand])
        owned = {id(t) for t in self.owner if t is not None}
        gone = duplicate_tracks(x, P, np.array([id(t) in owned for t in cand]), self.dup_gate)
        return {cand[k] for k in gone}

    def _adopt(self) -> None:
        """Orphaned outputs take over confirmed tracks nobody owns (optimal assignment)."""
        orphans = [q for q, t in enumerate(self.owner) if t is None]
        if not orphans:
            return
        owned = {id(t) for t in self.owner if t is not None}
        free = [t for t in self.tracks if id(t) not in owned]
        if not free:
            return
        pos = np.array([self._polar(t.state_vector) for t in free])        # (F, 2)
        held = self.held[orphans]                                         # (O, 2)
        cost = (held[:, None, 0] - pos[None, :, 0]) ** 2 + self.eta * (held[:, None, 1] - pos[None, :, 1]) ** 2
        for r, c in zip(*linear_sum_assignment(cost)):
            self.owner[orphans[r]] = free[c]

    def predict(self) -> Prediction:
        from rfstudy.trackers.kalman import _fallback

        if self.block < 0:
            return _fallback(self.params, self.n_targets)
        nxt = _stamp(self.block + 1, self.dt)
        out = np.array([self._predicted(t, nxt) if t is not None else tuple(self.held[q])
                        for q, t in enumerate(self.owner)])
        hw, s = self.params.sector_half_width, self.params.system
        return Prediction(np.clip(out[:, 0], -hw, hw)[None], np.clip(out[:, 1], s.r_min_m, s.r_cell_m)[None])

    @property
    def level_db(self) -> np.ndarray:
        """Each output's reflectivity level [dB] (:class:`~rfstudy.trackers.association.LevelLog`)."""
        return self.levels.level_db

    def diagnostics(self) -> dict[str, float]:
        return {"ss_tracks": float(len(self.tracks)),
                "ss_tentative": float(len(self.initiator.holding_tracks)),
                "ss_owned": float(sum(t is not None for t in self.owner)),
                "ss_associated": float(self.n_associated),
                "ss_jpda": float(self.jpda)}

    # -- state ---------------------------------------------------------------------------------
    @staticmethod
    def _pack(track) -> dict[str, Any]:
        from stonesoup.types.update import Update

        kind = [2 if isinstance(s, Update) and s.hypothesis else (1 if isinstance(s, Update) else 0)
                for s in track]
        return {"x": torch.from_numpy(np.stack([np.asarray(s.state_vector, dtype=float) for s in track])),
                "P": torch.from_numpy(np.stack([np.asarray(s.covar, dtype=float) for s in track])),
                "kind": torch.tensor(kind, dtype=torch.int64),
                "t_us": torch.tensor([_us(s.timestamp) for s in track], dtype=torch.int64)}

    @staticmethod
    def _unpack(state):
        from stonesoup.types.detection import Detection, MissedDetection
        from stonesoup.types.hypothesis import SingleHypothesis
        from stonesoup.types.prediction import GaussianStatePrediction
        from stonesoup.types.track import Track
        from stonesoup.types.update import GaussianStateUpdate

        states = []
        for x, P, k, t in zip(state["x"].numpy(), state["P"].numpy(), state["kind"].tolist(),
                              state["t_us"].tolist()):
            ts = _EPOCH + timedelta(microseconds=int(t))
            x, P = x.astype(float).copy(), P.astype(float).copy()
            if k == 0:
                states.append(GaussianStatePrediction(x, P, timestamp=ts))
            else:   # the deleters read only whether an update used a detection
                m = Detection(np.zeros((2, 1)), timestamp=ts) if k == 2 else MissedDetection(timestamp=ts)
                states.append(GaussianStateUpdate(x, P, SingleHypothesis(None, m), timestamp=ts))
        return Track(states)

    def state_dict(self) -> dict[str, Any]:
        index = {id(t): i for i, t in enumerate(self.tracks)}
        return {"block": self.block, "n_associated": self.n_associated,
                "tracks": [self._pack(t) for t in self.tracks],
                "holding": [self._pack(t) for t in self.initiator.holding_tracks],
                "owner": [index[id(t)] if t is not None else -1 for t in self.owner],
                "held": torch.from_numpy(self.held.copy()),
                "levels": self.levels.state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.block = int(state["block"])
        self.n_associated = int(state["n_associated"])
        self.tracks = [self._unpack(t) for t in state["tracks"]]
        self.initiator.holding_tracks = self._OrderedSet(self._unpack(t) for t in state["holding"])
        self.owner = [self.tracks[i] if i >= 0 else None for i in state["owner"]]
        self.held = state["held"].numpy().astype(float).copy()
        self.levels.load(state.get("levels"))


class StoneSoupGNNTracker(_StoneSoupTracker):
    """Stone Soup global nearest neighbour (``GNNWith2DAssignment``), gated, M-of-N, deletion."""

    name = "stonesoup_gnn"
    association = "gnn"


class StoneSoupJPDATracker(_StoneSoupTracker):
    """Stone Soup joint probabilistic data association (``JPDAwithEHM``), gated, M-of-N, deletion."""

    name = "stonesoup_jpda"
    association = "jpda"
