"""Association of measurements to tracks, shared by the trackers: the optimal assignment with or
without missed-detection hypotheses (``cv``, ``ddpm_plus``/``cnn_plus``), its two costs (angle,
Mahalanobis) and the chi-square gate on the squared innovation distance (``kf``, ``cv``, the Stone
Soup trackers); and the reflectivity levels the training blocks measure on the associated
detections (:func:`measured_levels`, :class:`LevelLog`: the range calibration of ``cv`` and the
Stone Soup trackers)."""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.stats import chi2


def nis_gate(prob: float, dof: int = 2) -> float:
    """The gate on the squared Mahalanobis distance (NIS) of a ``dof``-dimensional innovation that
    a correct measurement passes with probability ``prob``: the chi-square quantile; ``prob`` >= 1
    means no gate (infinity)."""
    return float(chi2.ppf(prob, dof)) if prob < 1 else float("inf")


def assign(cost, gate=np.inf, *, misses: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Optimal one-to-one assignment (Hungarian) of measurements (columns of ``cost``) to tracks
    (rows). Returns ``index`` (Q_tracks,) of the measurement given to each track and ``ok``
    (Q_tracks,) True where that pair's cost is below ``gate``.

    ``misses=False``: every track is given a measurement (as many as there are), then the pairs
    outside the gate are dropped. ``misses=True``: global nearest neighbour with missed-detection
    hypotheses (as Stone Soup's ``GNNWith2DAssignment``): each track may instead be *missed* at a
    cost of ``gate``, so the assignment is optimal over pairs and misses together and a track
    never takes a far measurement that a nearer track needs. ``index`` of a missed track is 0.
    ``gate`` may be one per track, ``(Q_tracks,)`` (tracks whose innovations differ in dimension)."""
    cost = np.asarray(cost, dtype=float)
    gate = np.broadcast_to(np.asarray(gate, dtype=float), cost.shape[:1])
    if misses and np.isfinite(gate).all():
        q, m = cost.shape
        big = 1e12                                       # a pair no solution takes when a miss is possible
        miss = np.full((q, q), big)
        np.fill_diagonal(miss, gate)                     # track q's own miss hypothesis
        rows, cols = linear_sum_assignment(np.concatenate([np.minimum(cost, big), miss], axis=1))
        index, ok = np.zeros(q, dtype=int), np.zeros(q, dtype=bool)
        paired = cols < m
        index[rows[paired]] = cols[paired]
        ok[rows[paired]] = cost[rows[paired], cols[paired]] < gate[rows[paired]]
        return index, ok
    rows, cols = linear_sum_assignment(cost)
    index = np.zeros(cost.shape[0], dtype=int)
    index[rows] = cols
    ok = cost[np.arange(cost.shape[0]), index] < gate
    return index, ok


def associate(track_angles, meas_angles, gate_rad: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """:func:`assign` on |delta theta|: the pair is kept when closer than ``gate_rad``."""
    return assign(np.abs(np.asarray(track_angles)[:, None] - np.asarray(meas_angles)[None, :]), gate_rad)


def measured_levels(truth, z, gate_rad: float) -> np.ndarray:
    """The reflectivity levels [dB] one training block measures ``(Q,)``: of each target
    (``truth`` ``(Q, 2)``, angle and distance) on the detection (``z`` ``(M, 2)``, distances not
    clipped) :func:`associate` gives it within ``gate_rad``
    (:func:`rfstudy.estimators.doa.reflectivity_level_db`), NaN where there is none (the range
    calibration of ``cv`` and the Stone Soup trackers)."""
    from rfstudy.estimators.doa import reflectivity_level_db

    truth, z = np.asarray(truth, dtype=float), np.asarray(z, dtype=float)
    idx, ok = associate(truth[:, 0], z[:, 0], gate_rad)
    return np.where(ok, reflectivity_level_db(truth[:, 1], z[idx, 1]), np.nan)


def mahalanobis_cost(z_pred, S, z) -> np.ndarray:
    r"""Squared Mahalanobis distances :math:`(\mathbf z_j - \hat{\mathbf z}_q)^T \mathbf S_q^{-1}
    (\mathbf z_j - \hat{\mathbf z}_q)` of every measurement ``z`` (M, 2) to every predicted
    track ``z_pred`` (Q, 2) with innovation covariance ``S`` (Q, 2, 2): the cost matrix (Q, M).
    ``z`` may be ``(Q, M, 2)``, measurement j as track q sees it (``cv``'s calibrated distances)."""
    z = np.asarray(z, dtype=float)
    nu = (z if z.ndim == 3 else z[None, :, :]) - np.asarray(z_pred, dtype=float)[:, None, :]   # (Q, M, 2)
    Sinv = np.linalg.inv(np.asarray(S, dtype=float))                                            # (Q, 2, 2)
    return np.einsum("qmi,qij,qmj->qm", nu, Sinv, nu)


class LevelLog:
    """The range calibration's reflectivity levels [dB] (``cv.calibration_blocks`` /
    ``stonesoup.calibration_blocks`` = ``blocks``; 0: no calibration): which blocks measure them
    (:meth:`measures`: the last ``blocks`` training blocks of ``n_train``), the levels added (one
    ``(Q,)`` row per block, of :func:`measured_levels`; the last ``blocks`` of them kept) and each
    target's level of them, :attr:`level_db` (:func:`rfstudy.estimators.doa.level_of_blocks`: their
    median; 0 dB, the unit reflectivity, before any). :meth:`state` / :meth:`load` are its
    checkpoint, one ``(n, Q)`` tensor."""

    def __init__(self, n_targets: int, blocks: int, n_train: int):
        self.n_targets, self.window = int(n_targets), int(blocks)
        self.keep = self.window or None
        self.start = int(n_train) - self.window           # the first calibration block
        self.load(None)

    def measures(self, obs) -> bool:
        """Whether block ``obs`` (an :class:`~rfstudy.core.types.Observation`) is a calibration
        block: a training block among the last ``blocks`` of them."""
        return self.window > 0 and bool(obs.training) and int(obs.block) >= self.start

    def add(self, levels) -> None:
        """One more block's levels ``(Q,)`` (NaN where it measured none)."""
        self.blocks.append(np.asarray(levels, dtype=float))
        if self.keep is not None:
            self.blocks = self.blocks[-int(self.keep):]
        self._update()

    def _update(self) -> None:
        from rfstudy.estimators.doa import level_of_blocks

        self.level_db = level_of_blocks(np.stack(self.blocks)) if self.blocks else np.zeros(self.n_targets)

    def state(self):
        import torch

        return torch.from_numpy(np.stack(self.blocks) if self.blocks else np.zeros((0, self.n_targets)))

    def load(self, state) -> None:
        """Restore :meth:`state` (``None``: empty)."""
        levels = np.zeros((0, self.n_targets)) if state is None else state.numpy().astype(float)
        self.blocks = list(levels.copy())
        self._update()
