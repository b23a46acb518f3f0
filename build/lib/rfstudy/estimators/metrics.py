r"""Error metrics of every figure: RSSE per block (by index, by assignment) and GOSPA.

All functions take arrays over blocks: angles [rad] and distances [m] of shape ``(B, Q)`` (one
block may be passed as ``(Q,)``), and return per-block arrays ``(B,)``. Angle errors are reported
in degrees, distance errors in metres (docs/decisions.md, scoring):

.. math:: \mathrm{RSSE}_\theta = \sqrt{\textstyle\sum_q (\theta_q - \hat\theta_q)^2}\ [\deg],\qquad
          \mathrm{RSSE}_d = \sqrt{\textstyle\sum_q (d_q - \hat d_q)^2}\ [\mathrm m].

**Units of the joint loss.** The per-target loss eq:per-target-loss-split,
:math:`\ell = (\theta-\hat\theta)^2 + \eta (d-\hat d)^2`, has :math:`\theta` in radians and
:math:`\eta` (``metrics.eta``) in rad²/m². GOSPA uses the same loss expressed in degrees, i.e.
multiplied by :math:`(180/\pi)^2`: base distance
:math:`\sqrt{\Delta\theta_{\deg}^2 + \eta_{\deg}\,\Delta d^2}` with
:math:`\eta_{\deg} = \eta\,(180/\pi)^2` deg²/m², so its cut-off ``metrics.gospa_c_deg`` is in
degrees (with the default :math:`\eta = 10^{-3}`, one metre of range error weighs as 1.81°).
The optimal assignment is the same in either unit.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import linear_sum_assignment

DEG = 180.0 / np.pi


class RSSE(NamedTuple):
    angle_deg: np.ndarray       # (B,) RSSE of the angles [deg]
    distance_m: np.ndarray | None   # (B,) RSSE of the distances [m] (None if not given)


class AssignedRSSE(NamedTuple):
    angle_deg: np.ndarray       # (B,)
    distance_m: np.ndarray      # (B,)
    assignment: np.ndarray      # (B, Q) int: estimate index assigned to true target q


class GOSPA(NamedTuple):
    """GOSPA per block and its split; ``total**p == localisation**p + missed**p + false**p``."""

    total: np.ndarray           # (B,) GOSPA distance [deg]
    localisation: np.ndarray    # (B,) (sum of assigned base distances^p)^(1/p)
    missed: np.ndarray          # (B,) (c^p/2 * number missed)^(1/p)
    false: np.ndarray           # (B,) (c^p/2 * number false)^(1/p)
    n_missed: np.ndarray        # (B,) int
    n_false: np.ndarray         # (B,) int


def _blocks(*arrays) -> list[np.ndarray]:
    out = [np.atleast_2d(np.asarray(a, dtype=float)) for a in arrays]
    return out


def rsse_by_index(true_angles, est_angles, true_distances=None, est_distances=None) -> RSSE:
    """RSSE per block with estimate q scored against target q (identity-keeping methods).

    Angles [rad] ``(B, Q)`` -> ``angle_deg`` (B,); distances [m] -> ``distance_m`` (B,), or None
    when no distances are given.
    """
    ta, ea = _blocks(true_angles, est_angles)
    if ta.shape != ea.shape:
        raise ValueError(f"angle shapes differ: {ta.shape} vs {ea.shape}")
    angle = DEG * np.sqrt(np.sum((ta - ea) ** 2, axis=-1))
    if true_distances is None and est_distances is None:
        return RSSE(angle, None)
    td, ed = _blocks(true_distances, est_distances)
    if td.shape != ed.shape:
        raise ValueError(f"distance shapes differ: {td.shape} vs {ed.shape}")
    return RSSE(angle, np.sqrt(np.sum((td - ed) ** 2, axis=-1)))


def pair_loss(true_angles, est_angles, true_distances, est_distances, *, eta: float) -> np.ndarray:
    r"""Per-target loss eq:per-target-loss-split for every (true q, estimate k) pair: ``(B, Q, K)``.

    .. math:: \ell_{qk} = (\theta_q - \hat\theta_k)^2 + \eta\,(d_q - \hat d_k)^2\quad[\mathrm{rad}^2]
    """
    ta, ea, td, ed = _blocks(true_angles, est_angles, true_distances, est_distances)
    return (ta[:, :, None] - ea[:, None, :]) ** 2 + eta * (td[:, :, None] - ed[:, None, :]) ** 2


def _assign(cost: np.ndarray) -> np.ndarray:
    """Optimal assignment per block of a ``(B, Q, K)`` cost, K >= Q: ``(B, Q)`` column indices."""
    # Hungarian algorithm per block (scipy, C); the costs themselves are built vectorised.
    return np.stack([linear_sum_assignment(c)[1] for c in cost]) if len(cost) else \
        np.zeros((0, cost.shape[1]), dtype=int)


def rsse_by_assignment(true_angles, est_angles, true_distances, est_distances, *,
                       eta: float) -> AssignedRSSE:
    """RSSE per block after the optimal assignment under eq:per-target-loss-split (set estimators).

    The assignment minimises sum_q l(q, pi(q)) with weight ``eta`` [rad²/m²]; the angle and
    distance RSSE are then those of that one assignment. Invariant to permuting the estimates.
    """
    ta, ea, td, ed = _blocks(true_angles, est_angles, true_distances, est_distances)
    if ta.shape != ea.shape or td.shape != ed.shape or ta.shape != td.shape:
        raise ValueError(f"shapes differ: {ta.shape}, {ea.shape}, {td.shape}, {ed.shape}")
    perm = _assign(pair_loss(ta, ea, td, ed, eta=eta))
    ea_p = np.take_along_axis(ea, perm, axis=1)
    ed_p = np.take_along_axis(ed, perm, axis=1)
    r = rsse_by_index(ta, ea_p, td, ed_p)
    return AssignedRSSE(r.angle_deg, r.distance_m, perm)


def rsse_by_sorting(true_values, est_values) -> np.ndarray:
    """RSSE per block under the optimal assignment on one axis alone: on a line, pairing the
    sorted truth with the sorted estimates minimises the sum of squared errors (any convex cost),
    so no Hungarian step is needed. ``(B, Q)`` -> ``(B,)`` in the inputs' units."""
    t, e = _blocks(true_values, est_values)
    if t.shape != e.shape:
        raise ValueError(f"shapes differ: {t.shape} vs {e.shape}")
    return np.sqrt(np.sum((np.sort(t, axis=-1) - np.sort(e, axis=-1)) ** 2, axis=-1))


def band95(std, n) -> np.ndarray:
    r"""Half-width of the two-sided 95 % Student t interval of a mean over ``n`` samples with sample
    standard deviation ``std``: :math:`t_{0.975,\,n-1}\,s/\sqrt n` (0 where n < 2). With 3 seeds
    t = 4.30, 2.2 times the normal 1.96 (docs/decisions.md, decision 10)."""
    from scipy.stats import t as student

    std, n = np.asarray(std, dtype=float), np.asarray(n, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        half = student.ppf(0.975, np.maximum(n - 1, 1)) * std / np.sqrt(n)
    return np.where(n >= 2, np.nan_to_num(half, nan=0.0), 0.0)


def gospa(true_angles, est_angles, true_distances, est_distances, *, c: float, p: float = 2.0,
          eta: float, alpha: float = 2.0) -> GOSPA:
    r"""Generalised OSPA (Rahmathullah et al. 2017) per block, alpha = 2, in degrees.

    .. math:: d_p^{(c,2)}(X,\hat X) = \Big[\min_\gamma \sum_{(q,k)\in\gamma} d(x_q,\hat x_k)^p
              + \tfrac{c^p}{2}\,(|X| - |\gamma| + |\hat X| - |\gamma|)\Big]^{1/p}

    with base distance :math:`d = \sqrt{\Delta\theta_{\deg}^2 + \eta(180/\pi)^2\Delta d^2}`
    (the per-target loss in degrees, see the module docstring) and only pairs with d < c assigned.

    Parameters
    ----------
    true_angles, true_distances : (B, Q); est_angles, est_distances : (B, K). NaN entries mark
        absent targets/estimates, so counts may vary per block.
    c : cut-off [deg] (``metrics.gospa_c_deg``); p : order (``metrics.gospa_p``);
    eta : weight of eq:per-target-loss-split [rad²/m²] (``metrics.eta``).
    """
    if alpha != 2:
        raise ValueError(f"only alpha = 2 is implemented, got {alpha}")
    ta, ea, td, ed = _blocks(true_angles, est_angles, true_distances, est_distances)
    B = ta.shape[0]
    base = DEG * np.sqrt(pair_loss(ta, ea, td, ed, eta=eta))       # (B, Q, K) [deg]
    present_t = ~(np.isnan(ta) | np.isnan(td))                      # (B, Q)
    present_e = ~(np.isnan(ea) | np.isnan(ed))                      # (B, K)
    # cost of a pair: min(d, c)^p; assigning at d >= c costs c^p = miss + false, i.e. unassigned
    cost = np.minimum(np.nan_to_num(base, nan=c), c) ** p
    loc = np.zeros(B)
    n_assigned = np.zeros(B, dtype=int)
    full = present_t.all(1) & present_e.all(1)
    for b in range(B):  # Hungarian per block; the NaN-free case skips the subsetting
        cb = cost[b] if full[b] else cost[b][np.ix_(present_t[b], present_e[b])]
        bb = base[b] if full[b] else base[b][np.ix_(present_t[b], present_e[b])]
        if cb.size == 0:
            continue
        rows, cols = linear_sum_assignment(cb)
        ok = bb[rows, cols] < c
        loc[b] = np.sum(bb[rows, cols][ok] ** p)
        n_assigned[b] = np.count_nonzero(ok)
    n_missed = present_t.sum(1) - n_assigned
    n_false = present_e.sum(1) - n_assigned
    missed = c ** p / 2 * n_missed
    false = c ** p / 2 * n_false
    root = 1.0 / p
    return GOSPA((loc + missed + false) ** root, loc ** root, missed ** root, false ** root,
                 n_missed, n_false)


# The names of :func:`score`'s metrics, also the columns of the closed-loop result table.
SCORE_COLUMNS: tuple[str, ...] = (
    "rsse_angle_deg_index", "rsse_distance_m_index",      # target q against output q
    "rsse_angle_deg_assign", "rsse_distance_m_assign",    # optimal assignment on angle alone / distance alone
    "rsse_angle_deg_assign_joint", "rsse_distance_m_assign_joint",   # one assignment on eq:per-target-loss-split
    "gospa", "gospa_loc", "gospa_missed", "gospa_false",  # GOSPA and its parts
)


def score(true_angles, est_angles, true_distances, est_distances, params) -> dict[str, np.ndarray]:
    """Every metric of a method's per-block estimates with the study's settings: a dict of ``(B,)``.

    Keys (:data:`SCORE_COLUMNS`, the result table's column names): ``rsse_angle_deg_index``,
    ``rsse_distance_m_index`` (by index); ``rsse_angle_deg_assign`` (optimal assignment on the
    angles alone: an angle score pairs on angle) and ``rsse_distance_m_assign`` (on the distances
    alone); ``rsse_angle_deg_assign_joint``, ``rsse_distance_m_assign_joint`` (one assignment on
    eq:per-target-loss-split with ``metrics.eta``, which at eta = 1e-3 weighs 10 m like 18°, so it
    mostly pairs on distance); ``gospa``, ``gospa_loc``, ``gospa_missed``, ``gospa_false``. Which
    RSSE a figure shows for a method is the caller's choice (``Tracker.keeps_identity``).
    """
    m = params.metrics
    idx = rsse_by_index(true_angles, est_angles, true_distances, est_distances)
    joint = rsse_by_assignment(true_angles, est_angles, true_distances, est_distances, eta=m.eta)
    g = gospa(true_angles, est_angles, true_distances, est_distances, c=m.gospa_c_deg, p=m.gospa_p,
              eta=m.eta)
    values = (idx.angle_deg, idx.distance_m, DEG * rsse_by_sorting(true_angles, est_angles),
              rsse_by_sorting(true_distances, est_distances), joint.angle_deg, joint.distance_m,
              g.total, g.localisation, g.missed, g.false)
    return dict(zip(SCORE_COLUMNS, values))
