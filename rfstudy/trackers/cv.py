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
* **an unresolved pair coasts** (``cv.merge_deg`` > 0, beyond the paper): where two targets
  are closer than the detector resolves with the same Doppler (tuning seed 100: 0.76 deg apart, a
  fifth of the array's beamwidth), the block gives one merged detection between them and a
  spurious one near it, a sidelobe with the merged one's Doppler; the assignment hands one track
  the merged detection and the other the spurious one, whose update takes that track's angular
  rate, and after the pair separates the two tracks go on with each other's targets
  (docs/decisions.md, "An unresolved pair coasts"). A track within ``cv.merge_deg`` of another
  track's prediction whose detection lies farther than ``cv.merge_step_deg`` from it and carries
  the Doppler of the other track's detection (within ``cv.merge_rate_mps``) coasts on its
  prediction, for at most ``cv.merge_blocks`` blocks in a row, without counting a miss;
* **restart**: a track that went ``cv.restart_misses`` blocks in a row without an estimate
  restarts on the nearest estimate no track holds (within ``cv.restart_window_deg`` of it, if
  that is > 0; else it coasts on), with zero rates of std ``cv.init_rate_std_*``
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

* **range rate from the Doppler** (``cv.range_rate: doppler``, beyond the paper; with
  ``cv.detector: relax``): each detection carries its scatterer's Doppler, :math:`f' = 2\dot
  d/\lambda`, measured to millimetres a second at +100 dB but aliased modulo
  :math:`\lambda/(2T_s)` = 5.35 m/s (:func:`rfstudy.estimators.doa.aliased_range_rate`). A track
  whose range rate is known to well within half that span (:meth:`GatedCVTracker.locked`)
  unwraps it about its predicted rate plus the centripetal term :math:`d\dot\theta^2 T` and
  updates the filter with it (:meth:`~rfstudy.trackers.kalman.ConstantVelocityKF.update_rate`),
  so the distance integrates the measured rate instead of following the amplitude distances,
  whose error is the level's bias; such a track weighs its amplitude distances with
  ``cv.doppler_distance_std_m``. In the training blocks the rate is unwrapped about the rate of
  the true distances (:meth:`~GatedCVTracker.truth_doppler_update`); a lock a whole span off
  (a turn faster than the prediction, an edge) shows as distance innovations that run off, and
  the lock's check (``cv.doppler_check_blocks``, :meth:`~GatedCVTracker.check_drift`) makes
  that track learn its rate again. ``cv.doppler_association_std_mps`` > 0 puts the wrapped rate
  innovation in the association's cost (:meth:`~GatedCVTracker.rate_cost`; off by default: no gain on
  the tuning seeds, where the crossing pairs that swap have the same rate modulo the span).
* **the level refitted in inference** (``cv.level_refit_blocks`` = W > 0, with the Doppler): a
  track's level is measured in the calibration blocks on the target it then follows; a track that
  swaps onto another target keeps it, and reads the new target's amplitude distances scaled by the
  ratio of the two levels. The Doppler gives a locked track's distance up to a constant (the
  integral :math:`s` of its range rate), the amplitudes give it up to a factor (the level), so the
  last W pairs of the raw amplitude distance :math:`r` and :math:`s` obey :math:`r = g\,(s + D)`
  with :math:`g = 10^{-\bar a/40}` the target's level and :math:`s + D` its distance; both are
  separable once the target has moved radially (``cv.level_refit_span_m`` over the window). Where
  the Theil-Sen line through the pairs puts the level ``cv.level_refit_min_db`` and
  ``cv.level_refit_sigmas`` standard errors away from the track's, the track takes that level and
  the distance :math:`s + D` (:meth:`GatedCVTracker.refit_level`). The filter's own distance is not
  the abscissa: the amplitude distances pull it, slowly, towards the wrong level's.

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
from rfstudy.trackers.association import LevelLog, assign, associate, mahalanobis_cost, measured_levels, nis_gate

DETECTORS = ("esprit", "music", "relax")  # cv.detector
ASSOCIATIONS = ("angle", "mahalanobis")   # cv.association
RANGE_RATES = ("none", "doppler")         # cv.range_rate


def theil_sen_slope(y: np.ndarray, x) -> np.ndarray:
    """Theil-Sen slope of each row of ``y`` ``(n, W)`` against ``x`` (``(W,)`` or ``(n, W)``): the
    median of the pairwise slopes, pairs with equal x left out (NaN where none is left)."""
    y = np.asarray(y, dtype=float)
    x = np.broadcast_to(np.asarray(x, dtype=float), y.shape)
    i, j = np.triu_indices(y.shape[1], 1)
    dx = x[:, i] - x[:, j]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.nanmedian(np.where(dx != 0, (y[:, i] - y[:, j]) / dx, np.nan), axis=1)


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
        self.restart_window_rad = float(np.radians(c.restart_window_deg))   # 0: any free detection
        self.max_step_rad = float(np.radians(c.max_step_deg))
        self.merge_rad = float(np.radians(c.merge_deg))                     # 0: a close pair is updated
        self.merge_blocks = int(c.merge_blocks)
        self.merge_step_rad = float(np.radians(c.merge_step_deg))
        self.merge_rate = float(c.merge_rate_mps)                          # 0: any Doppler
        self.coasting = np.zeros(self.n_targets, dtype=np.int64)            # blocks in a row a track coasted so
        self.n_coasts = 0
        self.missed = np.zeros(self.n_targets, dtype=np.int64)
        self.n_restarts = 0
        self._associated = float("nan")
        self.calibration_blocks = int(c.calibration_blocks)               # cv.calibration_blocks
        # the calibration blocks' levels [dB], the last calibration_blocks of them (the shadow of
        # rfstudy.trackers.plus.history adds one in every training block)
        self.levels = LevelLog(self.n_targets, self.calibration_blocks, int(s.n_train_blocks))
        self._range = (float(s.r_min_m), float(s.r_cell_m))
        if c.range_rate not in RANGE_RATES:
            raise ValueError(f"unknown cv.range_rate {c.range_rate!r}; known: {RANGE_RATES}")
        self.range_rate = c.range_rate                                    # cv.range_rate
        self.uses_doppler = c.range_rate == "doppler" and c.detector == "relax"   # the detector that measures one
        self.doppler_std = float(c.doppler_std_mps)
        self.unwrap_sigmas = float(c.doppler_unwrap_sigmas)
        self.doppler_distance_std = float(c.doppler_distance_std_m)
        self.check_blocks = int(c.doppler_check_blocks)
        self.association_rate_std = float(c.doppler_association_std_mps)     # 0: the rate not in the cost
        self.doppler_gate = float(c.doppler_gate_mps)                        # 0: every unwrapped rate taken
        self.bounce_margin = float(c.doppler_bounce_mps)                     # 0: the prediction's side of an arc
        self.n_bounces = 0
        self.gate_nis_rate = nis_gate(c.gate_prob, dof=3)
        # per track: the distance innovations of the last check_blocks Doppler blocks, newest first (NaN: none)
        self.drift = np.full((self.n_targets, max(self.check_blocks, 1)), np.nan)
        self.n_unlocks = 0
        self.truth_before = np.full((2, self.n_targets), np.nan)        # true distances of blocks l-1, l-2
        self.rate_span = float(params.wavelength / (2 * s.slot_duration_s))   # the Doppler's ambiguity [m/s]
        self._doppler = float("nan")
        if self.calibration_blocks > 0:
            self.meas_std = (self.meas_std[0], float(c.calibrated_std_distance_m))
        self.refit_blocks = int(c.level_refit_blocks)                    # 0: the calibration's level for good
        self.refit_span = float(c.level_refit_span_m)
        self.refit_min_db = float(c.level_refit_min_db)
        self.refit_sigmas = float(c.level_refit_sigmas)
        # per track: (raw amplitude distance, integrated range rate) of its last W Doppler blocks, newest first
        self.refit_window = np.full((self.n_targets, max(self.refit_blocks, 1), 2), np.nan)
        self.integrated = np.zeros(self.n_targets)                      # s: the range rate's integral [m]
        self.last_rate = np.full(self.n_targets, np.nan)                # x_{l-1|l-1}'s range rate
        self.refitted_db = np.full(self.n_targets, np.nan)              # a refit's level [dB]; NaN: none
        self.n_refits = 0

    @property
    def level_db(self) -> np.ndarray:
        """Each track's reflectivity level [dB]: its last refit's (:meth:`refit_level`), else the
        calibration blocks' (:class:`LevelLog`; 0 dB before any calibration block)."""
        return np.where(np.isfinite(self.refitted_db), self.refitted_db, self.levels.level_db)

    def estimates(self, obs: Observation) -> np.ndarray:
        """The block's detections ``(Q, 3)``: (angle [rad], LS distance [m], aliased range rate
        [m/s]) of ``cv.detector``, the distances not clipped to the cell where they are calibrated
        (:meth:`calibrated` clips); the range rate is that of the scatterer's Doppler
        (:func:`rfstudy.estimators.doa.relax_targets`), NaN for the detectors that measure none."""
        clip = self.calibration_blocks <= 0
        if self.detector == "relax":
            est, rate = doa.relax_targets(obs.echo, obs.transmit, self.n_targets, self.params, clip=clip)
        else:
            est = doa.estimate_targets(obs.echo, obs.transmit, self.n_targets, self.params, method=self.detector,
                                       clip=clip)
            rate = np.full(len(est.angles), np.nan)
        return np.stack([est.angles, est.distances, rate], axis=1)     # (Q, 3)

    def observe(self, obs: Observation) -> None:
        if obs.truth is not None and (obs.training or not self.kf.initialised):   # training blocks
            self.train(obs, self.estimates(obs) if self.calibrates(obs) else None)
            return
        self.track(self.estimates(obs), obs)

    def calibrates(self, obs: Observation) -> bool:
        """Whether block ``obs`` is one of the training blocks that measure the tracks' levels."""
        return self.levels.measures(obs)

    def train(self, obs: Observation, z: np.ndarray | None = None) -> None:
        """A training block: the filter corrected with the truth; in a calibration block
        (:meth:`calibrates`) with its detections ``z`` ``(Q, 3)``, each track's level measured on
        them and, with the Doppler, its range rate unwrapped about the truth's (module docstring).
        Detections given in the other training blocks are not used, whoever gives them (``cv``
        itself estimates none there; the learned trackers' filter is given every block's)."""
        truth = np.stack([obs.truth.angles, obs.truth.distances], axis=1)
        if not self.calibrates(obs):
            z = None
        if z is not None:
            self.levels.add(self.block_levels(z, truth))
        if not self.kf.initialised:
            self.kf.initialise(truth, self.truth_std, self.rate_std)
        else:
            self.kf.predict()
            self.kf.update(truth, self.truth_std)
            if z is not None and self.uses_doppler:               # each target's nearest detection's Doppler
                self.truth_doppler_update(z, truth)
        self.remember_truth(truth)

    def remember_truth(self, truth: np.ndarray) -> None:
        """Keep the true distances of a training block (``truth`` ``(Q, 2)``) for the rate of
        :meth:`truth_doppler_update`."""
        self.truth_before = np.stack([np.asarray(truth, dtype=float)[:, 1], self.truth_before[0]])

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
        """One block on detections ``z`` ``(Q, 3)`` (:meth:`estimates`; ``(Q, 2)``: no range rates):
        time update, gated association, update (the range rate's too, ``cv.range_rate``), restarts
        (the first block starts the filter on them). What happened stays readable until the next
        block: ``prior`` (x_{l|l-1}, ``(Q, 4)``; None on a start), ``assigned`` (the detection each
        track was given) and ``associated`` (inside the gate), ``restarted`` (Q,) flags."""
        if not self.kf.initialised:                                   # no training block: start on the estimates
            self.start(z, self.meas_std)
            return
        z = np.asarray(z, dtype=float)
        if z.shape[1] == 2:                                           # detections without a range rate
            z = np.column_stack([z, np.full(len(z), np.nan)])
        self._new_step()
        self.kf.predict()                                             # x_{l|l-1}
        self.prior = self.kf.x.copy()
        prior_P = self.kf.P.copy()
        std = self.measurement_std(prior_P)
        zc = self.calibrated(z)                                       # (Q, M, 3): as track q measures z
        cost, gate, misses = self._association_cost(zc, obs, std)
        idx, ok = assign(cost, gate, misses=misses)
        if self.max_step_rad > 0:                                     # cv.max_step_deg
            ok &= np.abs(z[idx, 0] - self.kf.x[:, 0]) < self.max_step_rad
        coast = (self.merged(self.prior, z[idx, 0] - self.prior[:, 0], z[idx, 2], ok) if self.merge_rad > 0
                 else np.zeros(self.n_targets, dtype=bool))
        ok &= ~coast
        self.assigned, self.associated = idx, ok
        self.measured = zc[np.arange(self.n_targets), idx]            # (Q, 3): each track's detection
        self.kf.update(self.measured[:, :2], std, mask=ok)            # gated x_{l|l}
        if self.uses_doppler:                                         # cv.range_rate
            used = self.doppler_update(self.measured[:, 2], ok, self.prior, prior_P)
            self.check_drift(self.measured[:, 1] - self.prior[:, 2], used)
            if self.refit_blocks > 0:                                 # cv.level_refit_blocks
                self.refit_level(z[idx, 1], used)
        self.missed = np.where(ok, 0, np.where(coast, self.missed, self.missed + 1))   # a pair's coast is no miss
        self._associated = float(ok.mean())
        free = np.ones(len(z), bool)
        free[idx[ok]] = False
        for q in np.flatnonzero(self.missed >= self.restart_misses):
            cand = np.flatnonzero(free)
            gap = np.abs(z[cand, 0] - self.kf.x[q, 0])
            if self.restart_window_rad > 0:                           # cv.restart_window_deg
                cand, gap = cand[gap < self.restart_window_rad], gap[gap < self.restart_window_rad]
            if not cand.size:
                continue
            j = cand[np.argmin(gap)]
            self._restart(q, zc[q, j])
            self.restarted[q] = True
            free[j] = False

    def merged(self, prior_x: np.ndarray, innovation: np.ndarray, aliased: np.ndarray, given) -> np.ndarray:
        """Which tracks coast this block (``cv.merge_deg`` > 0; module docstring), of predicted
        states ``prior_x`` ``(Q, 4)`` given a detection (``given`` (Q,) bool: assigned, inside the
        gate) that lies ``innovation`` (Q,) [rad] from them in angle with aliased range rate
        ``aliased`` (Q,): a track within ``cv.merge_deg`` of another given track's prediction whose
        detection lies more than ``cv.merge_step_deg`` away and, with ``cv.merge_rate_mps`` > 0,
        carries the Doppler of the other track's detection (within that, modulo the span; a
        detector without a Doppler never coasts a track so), unless it has coasted
        ``cv.merge_blocks`` blocks in a row already.
        That is the spurious detection of an unresolved pair: a sidelobe of the merged one, with its
        Doppler to a hundredth of a metre a second, where two targets the angle-Doppler fit resolves
        differ by more than its Doppler resolution (λ/(2 N T_s), 0.08 m/s); the track given the
        merged detection, between the two, is updated. The step is in degrees, not innovation stds:
        the filter's predicted angle std (about 1.4 deg at 300 deg/s² of process noise) is several
        times its steady-state error (0.3 deg), so a spurious detection 1.5 deg off is one predicted
        std away (tuning seed 100, block 204). Counts each track's run."""
        given = np.asarray(given, dtype=bool)
        close = (np.abs(prior_x[:, None, 0] - prior_x[None, :, 0]) < self.merge_rad) & given[:, None] & given[None, :]
        np.fill_diagonal(close, False)
        if self.merge_rate > 0:                                   # the wrapped difference of the two Dopplers
            other = aliased[None, :]
            with np.errstate(invalid="ignore"):
                close &= np.abs(doa.unwrap_range_rate(aliased[:, None], other, self.rate_span) - other) < self.merge_rate
        with np.errstate(invalid="ignore"):
            coast = close.any(axis=1) & (np.abs(innovation) > self.merge_step_rad) & (self.coasting < self.merge_blocks)
        self.coasting = np.where(coast, self.coasting + 1, 0)
        self.n_coasts += int(coast.sum())
        return coast

    def doppler_update(self, aliased, mask, prior_x: np.ndarray, prior_P: np.ndarray) -> np.ndarray:
        r"""The range-rate update of ``cv.range_rate: doppler`` on each track's detection's aliased
        range rate ``aliased`` (Q,), for the tracks in ``mask``, the filter holding x_{l|l} and
        (``prior_x``, ``prior_P``) x_{l|l-1}, P_{l|l-1}. The rate is unwrapped
        (:func:`~rfstudy.estimators.doa.unwrap_range_rate`) about the predicted one plus the
        centripetal term of straight motion, :math:`\dot d + d\dot\theta^2 T`, and used only where
        that reference is sure to lie within half the ambiguity span: ``cv.doppler_unwrap_sigmas``
        times :math:`\sqrt{P_{\dot d\dot d} + \sigma_v^2}` below ``span``/2 (a track that has just
        started learns its rate from the distances first). No gate on the rate's innovation: a turn
        changes the range rate by up to about 2 m/s a block, more than the filter's process noise
        says, and the nearest unwrapping follows it while it stays under span/2 a block (a gate
        would leave the reference behind until it is a whole span off); ``cv.doppler_gate_mps`` > 0
        sets one nevertheless, for the straight-line prediction (``cv.motion: straight``), whose
        rate is right to 0.07 m/s in the median. Returns which tracks used their Doppler, ``(Q,)``."""
        ref = self.rate_reference(prior_x)
        rate = doa.unwrap_range_rate(aliased, ref, self.rate_span)
        use = np.asarray(mask, bool) & np.isfinite(rate) & self.locked(prior_P)
        if self.doppler_gate > 0:                                     # cv.doppler_gate_mps
            with np.errstate(invalid="ignore"):
                use &= np.abs(rate - ref) <= self.doppler_gate
        if self.bounce_margin > 0 and self.kf.bounds is not None:    # cv.doppler_bounce_mps
            rate = self.bounce(aliased, use, prior_x, prior_P, ref, rate)
        self.kf.update_rate(rate, self.doppler_std, mask=use)
        self._doppler = float(use.mean())
        return use

    def bounce(self, aliased, use, prior_x, prior_P, ref, rate) -> np.ndarray:
        r"""The bounce read from the Doppler (``cv.doppler_bounce_mps`` = m > 0): a track whose
        predicted distance is within a block's travel of an arc of the sector (|ḋ| T plus two
        distance stds of r_min or R_cell) may have crossed it on either side of what its prediction
        says (the scene reflects a target there, negating its range rate), and the two sides give
        two references, ``ref`` and the reflected :math:`-\dot d + (\mathrm{ref} - \dot d)`. The
        Doppler ``aliased`` is unwrapped about both; where the other side's residual is smaller by
        more than m, the track goes to the other side (its range rate, and that row and column of
        its covariance, negated) and takes the rate unwrapped there. Returns the rates (Q,) to use."""
        lo, hi = float(self.kf.bounds[2]), float(self.kf.bounds[3])
        d, r = prior_x[:, 2], prior_x[:, 3]
        reach = np.abs(r) * self.kf.dt + 2 * np.sqrt(prior_P[:, 2, 2])
        near = (d - lo < reach) | (hi - d < reach)
        alt_ref = -r + (ref - r)
        alt = doa.unwrap_range_rate(aliased, alt_ref, self.rate_span)
        with np.errstate(invalid="ignore"):
            flip = use & near & (np.abs(alt - alt_ref) + self.bounce_margin < np.abs(rate - ref))
        for q in np.flatnonzero(flip):
            self.kf.x[q, 3] *= -1.0
            self.kf.P[q, 3, :] *= -1.0
            self.kf.P[q, :, 3] *= -1.0
            self.n_bounces += 1
        return np.where(flip, alt, rate)

    def rate_reference(self, x: np.ndarray) -> np.ndarray:
        r"""The range rate a Doppler is unwrapped about, of predicted states ``x`` ``(Q, 4)``: the
        predicted rate plus the centripetal term of straight motion, :math:`\dot d + d\dot\theta^2 T`
        (``cv.motion: straight``: the predicted rate alone, which has it already)."""
        if self.kf.motion == "straight":
            return x[:, 3].copy()
        return x[:, 3] + x[:, 2] * x[:, 1] ** 2 * self.kf.dt

    def rate_cost(self, aliased: np.ndarray, P: np.ndarray) -> np.ndarray:
        r"""The range rate's term of the association cost (``cv.doppler_association_std_mps`` =
        :math:`\sigma_a` > 0), ``(Q, M)``: for a track that is :meth:`locked`, the squared wrapped
        innovation :math:`\nu^2/(P_{\dot d\dot d} + \sigma_v^2 + \sigma_a^2)` of detection j's aliased rate
        ``aliased`` ``(Q, M)`` about its :meth:`rate_reference` (the filter holding x_{l|l-1} with
        covariance ``P``), 0 for the others and for detections without a Doppler. :math:`\sigma_a`
        allows for the turns (a range rate changes by up to about 2 m/s a block, more than the process
        noise says). Two targets that cross in angle seldom have the same Doppler modulo the span, so
        a track that would take its neighbour's detection pays for the neighbour's rate."""
        ref = self.rate_reference(self.kf.x)[:, None]
        nu = doa.unwrap_range_rate(aliased, ref, self.rate_span) - ref
        var = P[:, 3, 3] + self.doppler_std ** 2 + self.association_rate_std ** 2
        with np.errstate(invalid="ignore"):
            term = nu ** 2 / var[:, None]
        return np.where(self.locked(P)[:, None] & np.isfinite(term), term, 0.0)

    def truth_doppler_update(self, z: np.ndarray, truth: np.ndarray, tracks=None) -> None:
        r"""A training block's range-rate update: the Doppler of the detection nearest each target in
        angle (within twice ``cv.meas_std_angle_deg``) unwrapped about the rate of the true
        distances, :math:`(3d_l - 4d_{l-1} + d_{l-2})/2T` (second order; :math:`(d_l - d_{l-1})/T`
        after one block), and kept within a quarter span of it (another scatterer's Doppler is not
        taken). An absolute reference: the filter's own rate lags where a target accelerates
        faster than its process noise says (a close target passing at speed), and a lock on a
        lagging rate would be a whole span off. Track q is target q here; ``tracks`` (Q,) bool
        limits the update to some."""
        idx, ok = associate(truth[:, 0], z[:, 0], 2 * self.meas_std[0])
        d0, (d1, d2) = truth[:, 1], self.truth_before
        T = self.kf.dt
        ref = np.where(np.isfinite(d2), (3 * d0 - 4 * d1 + d2) / (2 * T), (d0 - d1) / T)
        rate = doa.unwrap_range_rate(z[idx, 2], ref, self.rate_span)
        with np.errstate(invalid="ignore"):
            use = ok & np.isfinite(rate) & (np.abs(rate - ref) < self.rate_span / 4)
        if tracks is not None:
            use &= np.asarray(tracks, dtype=bool)
        self.kf.update_rate(rate, self.doppler_std, mask=use)
        self._doppler = float(use.mean())

    def check_drift(self, innovation, used) -> None:
        r"""The lock's check (``cv.doppler_check_blocks`` = W > 0): a range rate unwrapped a whole
        span off (a turn or a crossing took the reference more than span/2 away) is held there by
        every later Doppler, and the track's distance runs off at span T a block (0.34 m) while its
        amplitude distances do not. So the distance innovations ``innovation`` (Q,) of the last W
        blocks with a Doppler (``used``) are kept, and where their Theil-Sen slope exceeds
        span T / 2 a block the track forgets its rate (its variance back to
        ``cv.init_rate_std_distance_mps``, its distance's up by the measurement's): it learns the
        rate again from its distances and locks again (:meth:`locked`)."""
        if self.check_blocks <= 0:
            return
        self.drift = np.concatenate([np.where(used, innovation, np.nan)[:, None], self.drift[:, :-1]], axis=1)
        full = np.isfinite(self.drift).all(axis=1)
        if not full.any():
            return
        blocks_ago = np.arange(self.check_blocks, dtype=float)
        slope = theil_sen_slope(self.drift[full], -blocks_ago)           # newest first: the drift per block
        off = np.flatnonzero(full)[np.abs(slope) > self.rate_span * self.kf.dt / 2]
        for q in off:
            self.kf.P[q, 3, 3] = self.rate_std[1] ** 2
            self.kf.P[q, 2, 2] += self.meas_std[1] ** 2
            self.forget_windows(q)
            self.n_unlocks += 1

    def forget_windows(self, q: int) -> None:
        """Track ``q``'s windows start again (a restart, an unlock): the lock's check and the level's
        refit both assume one track on one target with one rate lock throughout their window."""
        self.drift[q] = np.nan
        self.refit_window[q] = np.nan

    def refit_level(self, raw, used) -> None:
        r"""The level's refit (``cv.level_refit_blocks`` = W > 0; module docstring), the filter
        holding x_{l|l}: each track's range rate is integrated (trapezoid over the block, :math:`s`);
        each track in ``used`` (its Doppler taken this block) adds the pair (``raw`` (Q,), its
        detection's amplitude distance before any level, :math:`s`) to its window. A track with W
        pairs spanning ``cv.level_refit_span_m`` or more in :math:`s` fits :math:`r = g\,(s + D)`
        (Theil-Sen: the median of the pairwise slopes, the intercept the median residual), the
        slope's standard error from the residuals' MAD; where :math:`-40\log_{10} g` lies
        ``cv.level_refit_min_db`` and ``cv.level_refit_sigmas`` standard errors from the track's
        level, the track takes it and the distance :math:`s + D` (clipped to [r_min, R_cell]), and
        its window starts again."""
        rate = self.kf.x[:, 3]
        self.integrated += self.kf.dt * np.where(np.isfinite(self.last_rate), (self.last_rate + rate) / 2, rate)
        self.last_rate = rate.copy()
        raw = np.asarray(raw, dtype=float)
        u = np.flatnonzero(np.asarray(used, bool) & np.isfinite(raw) & (raw > 0))
        if not u.size:
            return
        pair = np.stack([raw[u], self.integrated[u]], axis=1)
        self.refit_window[u] = np.concatenate([pair[:, None], self.refit_window[u, :-1]], axis=1)
        full = u[np.isfinite(self.refit_window[u]).all(axis=(1, 2))]
        if not full.size:
            return
        r, x = self.refit_window[full, :, 0], self.refit_window[full, :, 1]
        spread = x.max(axis=1) - x.min(axis=1) >= self.refit_span
        g = theil_sen_slope(r, x)
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.median(r - g[:, None] * x, axis=1)
            res = r - g[:, None] * x - c[:, None]
            mad = 1.4826 * np.median(np.abs(res - np.median(res, axis=1, keepdims=True)), axis=1)
            se = mad / np.sqrt(((x - x.mean(axis=1, keepdims=True)) ** 2).sum(axis=1))
            level = -40.0 * np.log10(g)
        old = self.level_db[full]
        g_old = 10.0 ** (-old / 40.0)
        take = (spread & (g > 0) & np.isfinite(level) & (np.abs(level - old) >= self.refit_min_db)
                & (np.abs(g - g_old) >= self.refit_sigmas * se))
        for k in np.flatnonzero(take):
            q = full[k]
            self.refitted_db[q] = level[k]
            self.kf.x[q, 2] = np.clip(self.integrated[q] + c[k] / g[k], *self._range)
            self.refit_window[q] = np.nan
            self.n_refits += 1

    def _new_step(self) -> None:
        self.prior = None
        self.assigned = np.zeros(self.n_targets, dtype=int)
        self.measured = np.full((self.n_targets, 3), np.nan)
        self.associated = np.zeros(self.n_targets, dtype=bool)
        self.restarted = np.zeros(self.n_targets, dtype=bool)

    def start(self, z: np.ndarray, meas_std) -> None:
        """Start the filter on ``z`` ``(Q, 2)`` (std ``meas_std``, zero rates of std
        ``cv.init_rate_std_*``), with an empty record of the step (:meth:`track`)."""
        self._new_step()
        self.kf.initialise(z, meas_std, self.rate_std)

    def locked(self, P: np.ndarray) -> np.ndarray:
        """Which tracks (covariances ``P`` ``(Q, 4, 4)``) know their range rate well enough to unwrap
        a Doppler (:meth:`doppler_update`), ``(Q,)``; none without ``cv.range_rate: doppler`` and
        a detector that measures the Doppler (``cv.detector: relax``)."""
        if not self.uses_doppler:
            return np.zeros(len(P), dtype=bool)
        return self.unwrap_sigmas * np.sqrt(P[:, 3, 3] + self.doppler_std ** 2) < self.rate_span / 2

    def measurement_std(self, P: np.ndarray):
        """The (angle, distance) measurement std of each track, or one pair for all: a track whose
        range rate the Doppler holds (:meth:`locked`) weighs an amplitude distance with
        ``cv.doppler_distance_std_m`` (its error is the level's bias, not white noise)."""
        lock = self.locked(P)
        if not lock.any():
            return self.meas_std
        std = np.tile(np.asarray(self.meas_std, dtype=float), (len(P), 1))
        std[lock, 1] = self.doppler_distance_std
        return std

    def _association_cost(self, z: np.ndarray, obs: Observation, std=None) -> tuple[np.ndarray, float, bool]:
        """What :func:`~rfstudy.trackers.association.assign` solves (``cv.association``; the filter
        holds x_{l|l-1}): the cost (Q_tracks, Q) of giving detection j to predicted track q (``z``
        ``(Q_tracks, Q, 3)``: the detections as each track measures them, :meth:`calibrated`, with
        their aliased range rates), the gate, and whether a track may be missed instead.
        With ``cv.doppler_association_std_mps`` > 0 a locked track's
        cost adds its rate's term (:meth:`rate_cost`) and its gate is that of a 3-dimensional
        innovation at ``cv.gate_prob``."""
        if self.association == "mahalanobis":
            S = self.kf.innovation_covariance(self.meas_std if std is None else std)
            cost = mahalanobis_cost(self.kf.x @ _H.T, S, z[..., :2])
            if self.association_rate_std > 0 and self.uses_doppler:
                lock = self.locked(self.kf.P)
                return cost + self.rate_cost(z[..., 2], self.kf.P), np.where(lock, self.gate_nis_rate,
                                                                             self.gate_nis), True
            return cost, self.gate_nis, True
        return np.abs(self.kf.x[:, None, 0] - z[..., 0]), self.gate_rad, False

    def _restart(self, q: int, z) -> None:
        var = np.array([self.meas_std[0] ** 2, self.rate_std[0] ** 2, self.meas_std[1] ** 2, self.rate_std[1] ** 2])
        self.kf.x[q] = [z[0], 0.0, z[1], 0.0]
        self.kf.P[q] = np.diag(var)
        self.missed[q] = 0
        self.n_restarts += 1
        self.forget_windows(q)

    def predict(self) -> Prediction:
        if not self.kf.initialised:
            return _fallback(self.params, self.n_targets)
        return clipped_prediction(self.kf, self.params)

    def diagnostics(self) -> dict[str, float]:
        out = {"associated": self._associated, "restarts": float(self.n_restarts)}
        if self.refit_blocks > 0:
            out["refits"] = float(self.n_refits)
        if self.bounce_margin > 0:
            out["bounces"] = float(self.n_bounces)
        if self.merge_rad > 0:
            out["coasts"] = float(self.n_coasts)
        return {**out, "doppler": self._doppler, "unlocks": float(self.n_unlocks)} if self.uses_doppler else out

    def state_dict(self) -> dict[str, Any]:
        return {**filter_state(self.kf), "missed": torch.from_numpy(self.missed.copy()),
                "n_restarts": self.n_restarts, "associated": self._associated, "levels": self.levels.state(),
                "doppler": self._doppler, "truth_before": torch.from_numpy(self.truth_before.copy()),
                "drift": torch.from_numpy(self.drift.copy()), "n_unlocks": self.n_unlocks,
                **({"n_bounces": self.n_bounces} if self.bounce_margin > 0 else {}),
                **({"coasting": torch.from_numpy(self.coasting.copy()), "n_coasts": self.n_coasts}
                   if self.merge_rad > 0 else {}),
                **({"refit_window": torch.from_numpy(self.refit_window.copy()),
                    "refitted_db": torch.from_numpy(self.refitted_db.copy()), "n_refits": self.n_refits,
                    "integrated": torch.from_numpy(self.integrated.copy()),
                    "last_rate": torch.from_numpy(self.last_rate.copy())}
                   if self.refit_blocks > 0 else {})}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.levels.load(state.get("levels"))
        self.missed = state["missed"].numpy().astype(np.int64).copy()
        self.n_restarts = int(state["n_restarts"])
        self._associated = float(state["associated"])
        self._doppler = float(state.get("doppler", float("nan")))
        if "drift" in state:
            self.drift = state["drift"].numpy().copy()
            self.truth_before = state["truth_before"].numpy().copy()
            self.n_unlocks = int(state["n_unlocks"])
        self.n_bounces = int(state.get("n_bounces", 0))
        if self.merge_rad > 0:
            self.coasting = state["coasting"].numpy().astype(np.int64).copy()
            self.n_coasts = int(state["n_coasts"])
        if "refit_window" in state:
            self.refit_window = state["refit_window"].numpy().copy()
            self.refitted_db = state["refitted_db"].numpy().copy()
            self.n_refits = int(state["n_refits"])
            self.integrated = state["integrated"].numpy().copy()
            self.last_rate = state["last_rate"].numpy().copy()
        load_filter_state(self.kf, state)

class GenieCVTracker(GatedCVTracker):
    """``genie_cv``, a reference, not a method one could field: the ``cv`` filter with association
    by the truth. In every block it is given the block's true state (``uses_truth``), and each
    estimate is assigned (on angle) to a true target, kept within ``cv.gate_deg`` of it; a target
    without one coasts. What a constant-velocity tracker on these estimates attains when it never
    associates wrongly."""

    name = "genie_cv"
    uses_truth = True

    def _association_cost(self, z: np.ndarray, obs: Observation, std=None) -> tuple[np.ndarray, float, bool]:
        return np.abs(np.asarray(obs.truth.angles, dtype=float)[:, None] - z[..., 0]), self.gate_rad, False
