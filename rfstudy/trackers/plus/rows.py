r"""The per-target rows of ``ddpm_plus`` and ``cnn_plus``: packed states, conditioner features and
the rows of a training block (see :mod:`rfstudy.trackers.plus` for the design).

* :func:`pack_rows` / :func:`unpack_rows`: the state of one target, [sin theta, cos theta, rho(d)];
* :func:`snapshot_features` (``recurrent: false``) and :func:`recurrent_features`
  (``recurrent: true``): the conditioner rows, coordinates :data:`FEATURES_SNAPSHOT` /
  :data:`FEATURES_RECURRENT`;
* :func:`perturb`: the random prior error of a training row (``prior_noise_deg``, ...);
* :func:`training_rows`: conditioner and base rows of a training block whose truth is known.
"""
from __future__ import annotations

import numpy as np

from rfstudy.core.types import Observation, TargetState
from rfstudy.estimators.beams import BeamSelector
from rfstudy.estimators.features import distance_to_rho, state_bounds
from rfstudy.sim.array import illumination
from rfstudy.trackers.plus.components import SubspaceDetector, associate

#: feature names of one row, recurrent and not (the conditioner's coordinates, in order)
FEATURES_RECURRENT = ("u", "rho", "du_velocity", "drho_velocity", "du_measured", "drho_measured",
                      "associated", "illumination")
FEATURES_SNAPSHOT = ("u", "rho", "illumination", "rank")


def pack_rows(angles, rho) -> np.ndarray:
    """Per-target packed state [sin theta, cos theta, rho]: ``(..., Q)`` -> ``(..., Q, 3)``."""
    angles = np.asarray(angles, dtype=np.float64)
    return np.stack([np.sin(angles), np.cos(angles), np.asarray(rho, dtype=np.float64)], axis=-1)


def unpack_rows(x) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`pack_rows`: angles by atan2 and rho, ``(..., 3)`` -> two ``(...)``."""
    x = np.asarray(x, dtype=np.float64)
    return np.arctan2(x[..., 0], x[..., 1]), x[..., 2]


def sorted_label_rows(labels, n_targets: int) -> np.ndarray:
    """Packed label rows ``(R, 3)``, Q per block, as ``(B, Q, 3)`` sorted by angle within each block."""
    x = np.asarray(labels, dtype=np.float64).reshape(-1, int(n_targets), 3)
    order = np.argsort(np.arctan2(x[..., 0], x[..., 1]), axis=1)
    return np.take_along_axis(x, order[..., None], axis=1)


def recurrent_features(est_angles, est_rho, prev_angles, prev_rho, meas_angles, meas_rho, illum,
                       gate_rad: float) -> np.ndarray:
    """Rows of :data:`FEATURES_RECURRENT` for the Q tracks ``(Q, 8)``: the track's estimate of
    block l (sin theta, rho), its last change (a velocity), the associated subspace estimate
    relative to it (:func:`associate` inside ``gate_rad``, else a zero offset and a 0 flag) and
    the illumination of the track's direction."""
    idx, ok = associate(est_angles, meas_angles, gate_rad)
    u, up = np.sin(est_angles), np.sin(prev_angles)
    du_m = np.where(ok, np.sin(meas_angles[idx]) - u, 0.0)
    drho_m = np.where(ok, meas_rho[idx] - est_rho, 0.0)
    return np.stack([u, est_rho, u - up, est_rho - prev_rho, du_m, drho_m, ok.astype(float), illum], axis=-1)


def snapshot_features(meas_angles, meas_rho, illum) -> np.ndarray:
    """Rows of :data:`FEATURES_SNAPSHOT` for the Q sorted subspace estimates ``(Q, 4)``.

    ``rank`` = (q + 1/2) / Q, the row's place in the angle order. The label of sorted estimate q
    is the true target assigned to it, which on one angle axis is the q-th target in angle order
    (the sorted matching is optimal for |delta theta|). Where the estimate carries nothing (the
    paper's link budget) the best a row can do is the mean q-th order statistic of the targets'
    angles, which the rank lets the model learn, the echo-free ``grid`` reference of
    :mod:`rfstudy.study.diagnostics`; where the estimate is good the model follows it."""
    q = np.shape(meas_angles)[-1]
    rank = (np.arange(q) + 0.5) / q
    return np.stack([np.sin(meas_angles), meas_rho, illum, rank], axis=-1)


def perturb(rng: np.random.Generator, angles, rho, lo_deg: float, hi_deg: float, m_per_deg: float,
            d_range: float, n: int = 2, corr: float = 0.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` correlated perturbations of (angles, rho) of one block: per-target size log-uniform in
    [lo_deg, hi_deg] (angle) and ``m_per_deg`` metres per degree (distance, in rho units)."""
    q = np.shape(angles)[-1]
    if hi_deg <= 0:
        return [(np.asarray(angles, float).copy(), np.asarray(rho, float).copy()) for _ in range(n)]
    size = np.exp(rng.uniform(np.log(max(lo_deg, 1e-6)), np.log(hi_deg), q))          # (Q,) deg
    out, ea, ed = [], rng.standard_normal(q), rng.standard_normal(q)
    c = float(corr)
    for _ in range(n):
        out.append((angles + np.radians(size) * ea, rho + size * m_per_deg / d_range * ed))
        ea = c * ea + np.sqrt(1 - c * c) * rng.standard_normal(q)
        ed = c * ed + np.sqrt(1 - c * c) * rng.standard_normal(q)
    return out


def training_rows(params, obs: Observation, prev: TargetState, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Conditioner rows, base rows and the block's sorted subspace angles [rad] of a training
    block whose truth (of l and l-1) is known."""
    p = params.plus
    bounds = state_bounds(params)
    d_range = np.log(bounds["d_max"] / bounds["d_min"])
    q = len(obs.truth.angles)
    meas_a, meas_r = SubspaceDetector(params)(obs, q)
    V = BeamSelector(params).vectors(obs.beams)
    if not p.recurrent:
        c = snapshot_features(meas_a, meas_r, illumination(meas_a, V, obs.powers, params.tx_power_w))
        return c, pack_rows(meas_a, meas_r), meas_a
    rho_t = distance_to_rho(obs.truth.distances, **bounds)
    rho_p = distance_to_rho(prev.distances, **bounds)
    (pa, pr), (ea, er) = perturb(rng, np.asarray(prev.angles), rho_p, *p.prior_noise_deg, p.prior_noise_m, d_range,
                                 corr=p.prior_correlation)
    # block l's perturbation correlated with block l-1's: shift it onto block l's truth
    ea, er = ea - prev.angles + obs.truth.angles, er - rho_p + rho_t
    c = recurrent_features(ea, er, pa, pr, meas_a, meas_r, illumination(ea, V, obs.powers, params.tx_power_w),
                           np.radians(p.gate_deg))
    return c, pack_rows(ea, er), meas_a
