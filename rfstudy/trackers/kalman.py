r"""Benchmark (iv): a Kalman filter per target, constant velocity in (theta, d) (docs/decisions.md, decision 8).

State of target q in block l: :math:`\mathbf x_q = [\theta_q, \dot\theta_q, d_q, \dot d_q]^T`,
block period :math:`T = T_\mathrm{blk} = N T_s`,

.. math:: \mathbf x_{l+1} = \mathbf F\mathbf x_l + \mathbf w_l,\quad
          \mathbf F = \mathrm{blkdiag}(\mathbf F_1, \mathbf F_1),\
          \mathbf F_1 = \begin{bmatrix}1 & T\\ 0 & 1\end{bmatrix},\quad
          \mathbf w_l\sim\mathcal N(\mathbf 0, \mathrm{blkdiag}(\sigma_{\ddot\theta}^2\mathbf G,
          \sigma_{\ddot d}^2\mathbf G)),\ \mathbf G = \begin{bmatrix}T^4/4 & T^3/2\\ T^3/2 & T^2
          \end{bmatrix}

(piecewise-constant white acceleration; with ``motion="straight"`` the mean moves instead on the
straight line of its Cartesian velocity, :func:`straight_motion`, and the covariance by that map's
Jacobian), measured as :math:`\mathbf z = \mathbf H\mathbf x +
\mathbf v`, :math:`\mathbf H` picking :math:`(\theta, d)`, :math:`\mathbf v\sim\mathcal N(\mathbf 0,
\mathrm{diag}(\sigma_\theta^2, \sigma_d^2))`. Everything is vectorised over the Q targets
(batched ``(Q, 4, 4)`` covariances).
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from rfstudy.estimators import doa
from rfstudy.trackers.association import nis_gate
from rfstudy.trackers.base import Observation, Prediction, Tracker

_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
MODES = ("correct", "predict")    # kf.mode
MOTIONS = ("polar", "straight")   # cv.motion


class ConstantVelocityKF:
    """Q independent constant-velocity Kalman filters in (theta, d), vectorised over targets.

    Parameters
    ----------
    dt : block period T [s].
    accel_std : (sigma_theta_ddot [rad/s²], sigma_d_ddot [m/s²]), the process noise.
    motion : ``polar`` (the linear F above: theta and d each at constant rate) or ``straight``
        (:func:`straight_motion`: each target on the straight line of its velocity, the polar rates
        changing as that motion changes them).
    """

    def __init__(self, dt: float, accel_std, motion: str = "polar"):
        if motion not in MOTIONS:
            raise ValueError(f"unknown motion {motion!r}; known: {MOTIONS}")
        self.motion = motion
        self.dt = float(dt)
        T = self.dt
        F1 = np.array([[1.0, T], [0.0, 1.0]])
        G = np.array([[T ** 4 / 4, T ** 3 / 2], [T ** 3 / 2, T ** 2]])
        qa, qd = (float(s) for s in accel_std)
        self.F = np.zeros((4, 4))
        self.F[:2, :2] = self.F[2:, 2:] = F1
        self.Qw = np.zeros((4, 4))
        self.Qw[:2, :2], self.Qw[2:, 2:] = qa ** 2 * G, qd ** 2 * G
        self.x: np.ndarray | None = None     # (Q, 4) state mean
        self.P: np.ndarray | None = None     # (Q, 4, 4) state covariance
        self.bounds: tuple[float, float, float, float] | None = None   # (theta_lo, theta_hi, d_lo, d_hi): see reflect

    @property
    def initialised(self) -> bool:
        return self.x is not None

    def initialise(self, z, meas_std, rate_std) -> None:
        """Start from a measurement z (Q, 2) = (theta, d), zero rates with std ``rate_std``."""
        z = np.asarray(z, dtype=float)
        q = z.shape[0]
        self.x = np.zeros((q, 4))
        self.x[:, 0], self.x[:, 2] = z[:, 0], z[:, 1]
        var = np.array([meas_std[0] ** 2, rate_std[0] ** 2, meas_std[1] ** 2, rate_std[1] ** 2])
        self.P = np.broadcast_to(np.diag(var), (q, 4, 4)).copy()

    def predicted(self) -> tuple[np.ndarray, np.ndarray]:
        """Time update without changing the filter: x_{l+1|l} = F x, P_{l+1|l} = F P F^T + Q_w
        (``straight``: x_{l+1|l} = f(x), P_{l+1|l} = J P J^T + Q_w, :func:`straight_motion`),
        reflected at ``bounds`` when they are set (:meth:`reflect`)."""
        if self.motion == "straight":
            x, J = straight_motion(self.x, self.dt)
            P = J @ self.P @ np.swapaxes(J, 1, 2) + self.Qw
        else:
            x, P = self.x @ self.F.T, self.F @ self.P @ self.F.T + self.Qw
        return (x, P) if self.bounds is None else self.reflect(x, P, self.bounds)

    @staticmethod
    def reflect(x, P, bounds) -> tuple[np.ndarray, np.ndarray]:
        """Predicted means ``x`` ``(Q, 4)`` and covariances ``P`` ``(Q, 4, 4)`` reflected into
        ``bounds`` (:func:`reflect_states`); the covariance goes to J P J^T."""
        xr, J = reflect_states(x, bounds)
        return xr, J @ P @ np.swapaxes(J, 1, 2)

    def predict(self) -> None:
        """Advance the filter one block (time update in place)."""
        self.x, self.P = self.predicted()

    def update(self, z, meas_std, mask=None) -> None:
        r"""Measurement update with z (Q, 2), std (sigma_theta, sigma_d) (or one pair per target,
        ``(Q, 2)``); ``mask`` (Q,) picks targets.

        .. math:: \mathbf K = \mathbf P\mathbf H^T(\mathbf H\mathbf P\mathbf H^T + \mathbf R)^{-1},\
                  \mathbf x \leftarrow \mathbf x + \mathbf K(\mathbf z - \mathbf H\mathbf x),\
                  \mathbf P \leftarrow (\mathbf I-\mathbf K\mathbf H)\mathbf P(\mathbf I-\mathbf K
                  \mathbf H)^T + \mathbf K\mathbf R\mathbf K^T\ \text{(Joseph form)}
        """
        z = np.asarray(z, dtype=float)
        Rm = _noise(meas_std)
        PHt = self.P @ _H.T                                          # (Q, 4, 2)
        S = _H @ PHt + Rm                                            # innovation covariance (Q, 2, 2)
        K = np.linalg.solve(S, PHt.transpose(0, 2, 1)).transpose(0, 2, 1)   # P H^T S^{-1}
        innov = z - self.x @ _H.T                                    # (Q, 2)
        x_new = self.x + np.einsum("qij,qj->qi", K, innov)
        IKH = np.eye(4) - K @ _H
        P_new = IKH @ self.P @ IKH.transpose(0, 2, 1) + K @ Rm @ K.transpose(0, 2, 1)
        if mask is None:
            self.x, self.P = x_new, P_new
        else:
            m = np.asarray(mask, dtype=bool)
            self.x = np.where(m[:, None], x_new, self.x)
            self.P = np.where(m[:, None, None], P_new, self.P)

    def update_rate(self, rate, std: float, mask=None) -> None:
        r"""Measurement update with the range rate alone, :math:`z = \dot d + v`,
        :math:`v\sim\mathcal N(0, \sigma^2)` (``rate`` (Q,), ``std`` sigma [m/s]; ``mask`` (Q,)
        picks targets). With independent noises this after :meth:`update` is the update on
        (theta, d, d_dot) together; through the covariance of d and d_dot it also corrects d."""
        rate = np.asarray(rate, dtype=float)
        m = (np.ones(len(rate), bool) if mask is None else np.asarray(mask, dtype=bool)) & np.isfinite(rate)
        if not m.any():
            return
        P = self.P[m]                                                 # (M, 4, 4)
        s = P[:, 3, 3] + float(std) ** 2                              # innovation variance (M,)
        K = P[:, :, 3] / s[:, None]                                   # (M, 4)
        self.x[m] = self.x[m] + K * (rate[m] - self.x[m, 3])[:, None]
        IKH = np.eye(4) - K[:, :, None] * np.eye(4)[3][None, None, :]
        self.P[m] = IKH @ P @ IKH.transpose(0, 2, 1) + float(std) ** 2 * K[:, :, None] * K[:, None, :]

    def innovation_covariance(self, meas_std) -> np.ndarray:
        """S = H P H^T + R of every target (Q, 2, 2), R = diag(sigma_theta^2, sigma_d^2)."""
        return _H @ self.P @ _H.T + _noise(meas_std)

    def innovation_nis(self, z, meas_std) -> np.ndarray:
        """Squared Mahalanobis distance of the innovation z - H x under S = H P H^T + R, per target (Q,)."""
        S = self.innovation_covariance(meas_std)
        innov = np.asarray(z, dtype=float) - self.x @ _H.T
        return np.einsum("qi,qi->q", innov, np.linalg.solve(S, innov[..., None])[..., 0])

    def nees(self, x_true) -> np.ndarray:
        """Normalised estimation error squared (x - x_true)^T P^{-1} (x - x_true) per target, (Q,)."""
        e = self.x - np.asarray(x_true, dtype=float)
        return np.einsum("qi,qi->q", e, np.linalg.solve(self.P, e[..., None])[..., 0])


def _noise(meas_std) -> np.ndarray:
    """R = diag(sigma_theta^2, sigma_d^2): ``(2, 2)`` for one pair of stds, ``(Q, 2, 2)`` for one per target."""
    std = np.asarray(meas_std, dtype=float)
    if std.ndim == 1:
        return np.diag(std ** 2)
    R = np.zeros((*std.shape, 2))
    R[:, 0, 0], R[:, 1, 1] = std[:, 0] ** 2, std[:, 1] ** 2
    return R


def straight_motion(x, T: float) -> tuple[np.ndarray, np.ndarray]:
    r"""States ``x`` ``(Q, 4)`` (theta, theta_dot, d, d_dot) moved on for ``T`` seconds along the
    straight line of their Cartesian velocity (the scene's nearly-constant velocity, decision 4):
    with :math:`\mathbf p = d(\cos\theta, \sin\theta)` and :math:`\mathbf v = \dot d(\cos\theta,
    \sin\theta) + d\dot\theta(-\sin\theta, \cos\theta)`, :math:`\mathbf p' = \mathbf p + \mathbf v T`,
    :math:`d' = |\mathbf p'|`, :math:`\theta' = \operatorname{atan2}(p'_y, p'_x)`, :math:`\dot d' =
    \mathbf p'\cdot\mathbf v/d'`, :math:`\dot\theta' = (\mathbf p'\times\mathbf v)/d'^2`. To first
    order in T the range rate gains the centripetal :math:`d\dot\theta^2 T` and the angular rate
    :math:`-2\dot d\dot\theta T/d`, which the linear polar model leaves to its process noise. Returns
    ``(x', J)``, J ``(Q, 4, 4)`` the map's Jacobian at ``x``. The scene reflects a target at the
    sector's edges after such a step (:meth:`rfstudy.sim.scene.Scene._reflect`), as
    :func:`reflect_states` does after this map."""
    x = np.asarray(x, dtype=float)
    th, w, d, r = x[:, 0], x[:, 1], x[:, 2], x[:, 3]
    c, s = np.cos(th), np.sin(th)
    n = len(x)
    # (theta, theta_dot, d, d_dot) -> (px, py, vx, vy), and its Jacobian A
    px, py = d * c, d * s
    vx, vy = r * c - d * w * s, r * s + d * w * c
    A = np.zeros((n, 4, 4))
    A[:, 0, 0], A[:, 0, 2] = -d * s, c
    A[:, 1, 0], A[:, 1, 2] = d * c, s
    A[:, 2, 0], A[:, 2, 1], A[:, 2, 2], A[:, 2, 3] = -r * s - d * w * c, -d * s, -w * s, c
    A[:, 3, 0], A[:, 3, 1], A[:, 3, 2], A[:, 3, 3] = r * c - d * w * s, d * c, w * c, s
    # T seconds on: p' = p + v T (B), then back to polar (C)
    qx, qy = px + vx * T, py + vy * T
    d2 = qx ** 2 + qy ** 2
    dn = np.sqrt(d2)
    dot, crs = qx * vx + qy * vy, qx * vy - qy * vx
    out = np.stack([np.arctan2(qy, qx), crs / d2, dn, dot / dn], axis=1)
    C = np.zeros((n, 4, 4))                                             # d(out)/d(qx, qy, vx, vy)
    C[:, 0, 0], C[:, 0, 1] = -qy / d2, qx / d2
    C[:, 1, 0], C[:, 1, 1] = vy / d2 - 2 * crs * qx / d2 ** 2, -vx / d2 - 2 * crs * qy / d2 ** 2
    C[:, 1, 2], C[:, 1, 3] = -qy / d2, qx / d2
    C[:, 2, 0], C[:, 2, 1] = qx / dn, qy / dn
    C[:, 3, 0], C[:, 3, 1] = vx / dn - dot * qx / dn ** 3, vy / dn - dot * qy / dn ** 3
    C[:, 3, 2], C[:, 3, 3] = qx / dn, qy / dn
    B = np.eye(4)
    B[0, 2] = B[1, 3] = T
    return out, C @ B @ A


def reflect_states(x, bounds) -> tuple[np.ndarray, np.ndarray]:
    r"""States ``x`` ``(Q, 4)`` (theta, theta_dot, d, d_dot) reflected back into ``bounds`` =
    (theta_lo, theta_hi, d_lo, d_hi) as the scene reflects its targets
    (:meth:`rfstudy.sim.scene.Scene._reflect`: the position mirrored in the edge, the velocity
    component normal to it negated, the other kept). Beyond a straight edge of the sector theta goes
    to :math:`2\theta_e - \theta` and the angular rate is negated (d unchanged: linear); beyond an
    arc d goes to :math:`d' = 2 d_e - d`, the range rate is negated and the tangential velocity
    :math:`d\dot\theta` is kept, so :math:`\dot\theta' = \dot\theta\, d / d'`. Returns
    ``(x', J)``: the reflected states and the map's Jacobians ``(Q, 4, 4)`` at ``x`` (the identity
    where nothing is reflected), with which a covariance goes to :math:`\mathbf J\mathbf P\mathbf J^T`."""
    x = np.array(x, dtype=float)
    J = np.broadcast_to(np.eye(4), (len(x), 4, 4)).copy()
    th_lo, th_hi, d_lo, d_hi = (float(b) for b in bounds)
    flip = (x[:, 0] > th_hi) | (x[:, 0] < th_lo)                         # straight edges
    edge = np.where(x[:, 0] > th_hi, th_hi, th_lo)
    x[flip, 0] = 2 * edge[flip] - x[flip, 0]
    x[flip, 1] *= -1.0
    J[flip, 0, 0] = J[flip, 1, 1] = -1.0
    out = (x[:, 2] > d_hi) | (x[:, 2] < d_lo)                            # arcs
    e = np.where(x[:, 2] > d_hi, d_hi, d_lo)[out]
    d, rate = x[out, 2], x[out, 1]
    d2 = 2 * e - d
    Jd = np.broadcast_to(np.eye(4), (int(out.sum()), 4, 4)).copy()
    Jd[:, 1, 1] = d / d2
    Jd[:, 1, 2] = rate * 2 * e / d2 ** 2
    Jd[:, 2, 2] = Jd[:, 3, 3] = -1.0
    x[out, 1], x[out, 2], x[out, 3] = rate * d / d2, d2, -x[out, 3]
    J[out] = Jd @ J[out]
    return x, J


def sector_bounds(params) -> tuple[float, float, float, float]:
    """The scene's annular sector as :func:`reflect_states` takes it: (theta_lo, theta_hi, d_lo, d_hi)."""
    hw, s = float(params.sector_half_width), params.system
    return (-hw, hw, float(s.r_min_m), float(s.r_cell_m))


def filter_from(section, system):
    """The constant-velocity filter of a parameter section (``kf:``, ``cv:``) and its three noise
    settings in radians and metres: ``(filter, meas_std, truth_std, rate_std)``."""
    kf = ConstantVelocityKF(system.n_slots * system.slot_duration_s,
                            (np.radians(section.accel_std_angle_deg_s2), section.accel_std_distance_mps2),
                            motion=section.get("motion", "polar"))
    return (kf, (np.radians(section.meas_std_angle_deg), section.meas_std_distance_m),
            (np.radians(section.truth_meas_std_angle_deg), section.truth_meas_std_distance_m),
            (np.radians(section.init_rate_std_angle_deg_s), section.init_rate_std_distance_mps))


def clipped_prediction(kf: ConstantVelocityKF, params) -> Prediction:
    """:math:`\\mathbf H\\mathbf F\\mathbf x_{l|l}` clipped into the sector and [r_min, R_cell] (the filter itself is not)."""
    x, _ = kf.predicted()                                             # x_{l+1|l}
    hw = params.sector_half_width
    s = params.system
    return Prediction(np.clip(x[:, 0], -hw, hw)[None], np.clip(x[:, 2], s.r_min_m, s.r_cell_m)[None])


def filter_state(kf: ConstantVelocityKF) -> dict[str, Any]:
    """The filter's part of a tracker's ``state_dict`` (tensors and Python scalars)."""
    state: dict[str, Any] = {"initialised": kf.initialised}
    if kf.initialised:
        state["x"] = torch.from_numpy(kf.x.copy())
        state["P"] = torch.from_numpy(kf.P.copy())
    return state


def load_filter_state(kf: ConstantVelocityKF, state: dict[str, Any]) -> None:
    """Inverse of :func:`filter_state`."""
    if state["initialised"]:
        kf.x = state["x"].numpy().astype(float).copy()
        kf.P = state["P"].numpy().astype(float).copy()
    else:
        kf.x = kf.P = None


class KalmanTracker(Tracker):
    """The KF benchmark: one constant-velocity filter per target (``keeps_identity``: output q is track q).

    * Training blocks: corrected with the true state of block l (measurement std
      ``kf.truth_meas_std_*``), so the filter learns each target's rates.
    * Inference blocks, ``kf.mode == "correct"``: corrected with the block's MUSIC angles and LS
      distances (:func:`rfstudy.estimators.doa.estimate_targets`), matched to the predicted tracks by the
      optimal assignment (scipy ``linear_sum_assignment``) under eq:per-target-loss-split with
      ``metrics.eta``; measurement std ``kf.meas_std_*``.
    * ``kf.gate_prob`` > 0 (beyond the paper; default 0 = no gate): in inference a matched estimate
      corrects its track only if its squared Mahalanobis innovation is below the
      :math:`\\chi^2_2` quantile of ``gate_prob``; a gated-out track coasts on its prediction.
    * ``kf.mode == "predict"``: the paper's other reading; no correction in inference, the filter
      coasts on its training-phase state.

    The first observation initialises the tracks (truth if given, else MUSIC+LS) with zero rates
    of std ``kf.init_rate_std_*``. :meth:`predict` returns :math:`\\mathbf H\\mathbf F\\mathbf x_{l|l}`
    clipped into the sector and [r_min, R_cell] (the filter itself is not clipped).
    """

    name = "kf"
    keeps_identity = True
    sections = frozenset({"kf"})

    def __init__(self, params, n_targets: int, *, seed: int):
        super().__init__(params, n_targets, seed=seed)
        k, s = params.kf, params.system
        if k.mode not in MODES:
            raise ValueError(f"unknown kf.mode {k.mode!r}; known: {MODES}")
        self.mode = k.mode
        self.kf, self.meas_std, self.truth_std, self.rate_std = filter_from(k, s)
        self.eta = float(params.metrics.eta)
        # chi2_2 quantile on the squared innovation distance; kf.gate_prob = 0: no gate
        self.gate = nis_gate(k.gate_prob) if k.gate_prob > 0 else None
        self.n_corrections = 0                # diagnostics: blocks corrected so far

    def _measure(self, obs: Observation) -> tuple[np.ndarray, tuple[float, float]]:
        """This block's measurement (Q, 2) and its std: the truth, or matched MUSIC + LS."""
        if obs.truth is not None:
            return np.stack([obs.truth.angles, obs.truth.distances], axis=1), self.truth_std
        est = doa.estimate_targets(obs.echo, obs.transmit, self.n_targets, self.params, method="music")
        z = np.stack([est.angles, est.distances], axis=1)
        if self.kf.initialised:
            prior = self.kf.x @ _H.T                                  # H x_{l|l-1}: (Q, 2)
            # per-target loss eq:per-target-loss-split between track q and estimate k
            cost = (prior[:, None, 0] - z[None, :, 0]) ** 2 + self.eta * (prior[:, None, 1] - z[None, :, 1]) ** 2
            z = z[linear_sum_assignment(cost)[1]]
        return z, self.meas_std

    def observe(self, obs: Observation) -> None:
        if self.kf.initialised:
            self.kf.predict()                                         # x_{l|l-1}
        if not obs.training and self.mode == "predict" and self.kf.initialised:
            return                                                    # prediction only
        z, std = self._measure(obs)
        if not self.kf.initialised:
            self.kf.initialise(z, std, self.rate_std)
            return
        if self.gate is not None and not obs.training:
            self.kf.update(z, std, mask=self.kf.innovation_nis(z, std) <= self.gate)   # gated x_{l|l}
        else:
            self.kf.update(z, std)                                    # x_{l|l}
        self.n_corrections += 1

    def predict(self) -> Prediction:
        if not self.kf.initialised:
            return _fallback(self.params, self.n_targets)
        return clipped_prediction(self.kf, self.params)

    def diagnostics(self) -> dict[str, float]:
        if not self.kf.initialised:
            return {}
        return {"kf_angle_std_deg": float(np.degrees(np.sqrt(self.kf.P[:, 0, 0]).mean())),
                "kf_distance_std_m": float(np.sqrt(self.kf.P[:, 2, 2]).mean())}

    def state_dict(self) -> dict[str, Any]:
        return {**filter_state(self.kf), "n_corrections": self.n_corrections}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.n_corrections = int(state["n_corrections"])
        load_filter_state(self.kf, state)


def _fallback(params, n_targets: int) -> Prediction:
    """Before any observation: targets evenly spread over the sector at mid range (deterministic)."""
    hw = params.sector_half_width
    s = params.system
    angles = np.linspace(-hw, hw, n_targets + 2)[1:-1]
    return Prediction(angles[None], np.full((1, n_targets), 0.5 * (s.r_min_m + s.r_cell_m)))
