r"""The parts ``ddpm_plus`` and ``cnn_plus`` are assembled from (as Stone Soup's trackers are from a
detector, an associator, an initiator and a deleter): each a small object with its own state.

* :class:`SubspaceDetector`: the block's subspace estimate of Q targets (``subspace``: ESPRIT or
  MUSIC angles with LS distances), sorted by angle;
* :func:`~rfstudy.trackers.association.associate`: optimal one-to-one assignment on angle (Hungarian) with a gate;
* :class:`TrackStore`: the recurrent tracks (this block's and the last block's estimate), the
  blocks each went unassociated and the re-acquisition of lost tracks (``reacquire_blocks``);
* :class:`EchoGate`: ``validate_echo``, the once-per-run decision whether the echo beats an
  echo-free fallback on the training blocks, and that fallback;
* :class:`FrozenNorm`: Norm_c / Norm_x, fitted once and then frozen.

The rows these parts feed the model head are built by :mod:`rfstudy.trackers.plus.rows`.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from rfstudy.core.types import Observation, TargetState
from rfstudy.estimators import doa
from rfstudy.estimators.features import distance_to_rho, state_bounds
from rfstudy.trackers.association import associate  # noqa: F401  (a part of these trackers too)

SUBSPACES = ("esprit", "music")


class SubspaceDetector:
    """The block's subspace estimate (sorted angles [rad], rho) of ``plus.subspace``
    (:func:`rfstudy.estimators.doa.estimate_targets`)."""

    def __init__(self, params):
        self.params, self.method = params, params.plus.subspace
        self.bounds = state_bounds(params)

    def __call__(self, obs: Observation, n_targets: int) -> tuple[np.ndarray, np.ndarray]:
        est = doa.estimate_targets(obs.echo, obs.transmit, n_targets, self.params, method=self.method)
        return np.asarray(est.angles), distance_to_rho(est.distances, **self.bounds)


def assign_truth(base_angles, nxt: TargetState) -> np.ndarray:
    """Index of the true target of block l+1 assigned (on angle) to each base row."""
    return associate(base_angles, nxt.angles)[0]


def validation_rsse_deg(estimates, truths) -> float:
    """Mean over blocks of the angle RSSE [deg] of sorted ``estimates`` against sorted ``truths``
    ``(B, Q)`` [rad] (on one angle axis the sorted matching is the optimal assignment)."""
    e, t = np.sort(np.asarray(estimates, float), -1), np.sort(np.asarray(truths, float), -1)
    return float(np.degrees(np.sqrt(((e - t) ** 2).sum(-1))).mean())


def _tensor(a):
    return None if a is None else torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64).copy())


def _array(t):
    return None if t is None else t.numpy().copy()


def _pair(p):
    return None if p is None else [_tensor(p[0]), _tensor(p[1])]


def _unpair(p):
    return None if p is None else (_array(p[0]), _array(p[1]))


class FrozenNorm:
    """Per-coordinate mean and std of the training rows, fitted once and then frozen (Norm_c, Norm_x)."""

    def __init__(self, dim: int, eps: float):
        self.mean, self.std, self.eps, self.fitted = np.zeros(dim), np.ones(dim), float(eps), False

    def fit(self, rows) -> None:
        rows = np.asarray(rows, dtype=np.float64)
        self.mean, self.std, self.fitted = rows.mean(0), rows.std(0), True

    def __call__(self, x):
        return (np.asarray(x, dtype=np.float64) - self.mean) / (self.std + self.eps)

    def inverse(self, y):
        return np.asarray(y, dtype=np.float64) * (self.std + self.eps) + self.mean

    def state_dict(self):
        return {"mean": torch.from_numpy(self.mean.copy()), "std": torch.from_numpy(self.std.copy()),
                "fitted": self.fitted}

    def load_state_dict(self, s):
        self.mean, self.std = s["mean"].numpy().copy(), s["std"].numpy().copy()
        self.fitted = bool(s["fitted"])


class TrackStore:
    """Recurrent tracks (``recurrent: true``): the tracker's own estimate of every track for the
    current block (``est``) and the previous one (``prev``), (angles [rad], rho) with (Q,) each,
    and how many blocks in a row each track went without an associated subspace estimate."""

    def __init__(self, n_targets: int, *, gate_deg: float, reacquire_blocks: int, reacquire_illumination: float):
        self.n_targets = int(n_targets)
        self.gate_rad = float(np.radians(gate_deg))
        self.reacquire_blocks, self.reacquire_illumination = int(reacquire_blocks), float(reacquire_illumination)
        self.reset()

    def reset(self) -> None:
        self.est: tuple[np.ndarray, np.ndarray] | None = None
        self.prev: tuple[np.ndarray, np.ndarray] | None = None
        self.missed = np.zeros(self.n_targets, dtype=np.int64)
        self.n_reacquired = 0

    def advance(self, angles, rho) -> None:
        """The tracks move on to the prediction of block l+1."""
        self.prev = self.est
        self.est = (np.asarray(angles), rho)

    def reacquire(self, meas_a, lit) -> None:
        """Track management (``reacquire_blocks`` > 0): a track with no associated subspace
        estimate for that many blocks in a row jumps to the nearest estimate that no track holds
        and whose direction is lit (``lit``: illumination >= ``reacquire_illumination``), with
        zero velocity; its distance is kept (LS distances carry little, notebook 05)."""
        idx, ok = associate(self.est[0], meas_a, self.gate_rad)
        self.missed = np.where(ok, 0, self.missed + 1)
        free = np.ones(len(meas_a), bool)
        free[idx[ok]] = False
        free &= lit
        est_a, est_r = self.est[0].copy(), self.est[1].copy()
        prev_a, prev_r = self.prev[0].copy(), self.prev[1].copy()
        n = 0
        for q in np.argsort(-self.missed, kind="stable"):
            if self.missed[q] < self.reacquire_blocks or not free.any():
                break
            cand = np.flatnonzero(free)
            j = cand[np.argmin(np.abs(meas_a[cand] - est_a[q]))]
            est_a[q], prev_a[q], prev_r[q] = meas_a[j], meas_a[j], est_r[q]
            free[j] = False
            self.missed[q] = 0
            n += 1
        self.est, self.prev = (est_a, est_r), (prev_a, prev_r)
        self.n_reacquired = n

    def state_dict(self) -> dict[str, Any]:
        return {"est": _pair(self.est), "prev": _pair(self.prev), "missed": torch.from_numpy(self.missed.copy()),
                "n_reacquired": int(self.n_reacquired)}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        self.est, self.prev = _unpair(s["est"]), _unpair(s["prev"])
        self.missed = s["missed"].numpy().astype(np.int64).copy()
        self.n_reacquired = int(s["n_reacquired"])


class EchoGate:
    """``validate_echo``: is the echo worth trusting in this run? In the training blocks the truth
    is known: :meth:`record` keeps, per block, the sorted true angles, the sorted subspace angles
    and the true distances in the angle order (3, Q). At the first inference block
    :meth:`decide` fits two echo-free predictions on the first half of them (:meth:`candidates`)
    and scores them and the subspace estimates on the second half (angle RSSE by assignment,
    :func:`validation_rsse_deg`); the better candidate, refitted on every training block, is the
    fallback, and the echo is used only if the subspace estimates beat it. With fewer than two
    training blocks (or ``enabled`` False) the echo is used.

    ``prior_rows`` is the echo-free rank prior ``(Q, 3)`` (packed [sin, cos, rho] rows), given by
    the study layer (:func:`rfstudy.study.pretraining.rank_prior`) before the first decision."""

    def __init__(self, n_targets: int, bounds: dict, *, enabled: bool):
        self.n_targets, self.bounds, self.enabled = int(n_targets), bounds, bool(enabled)
        self.prior_rows: np.ndarray | None = None
        self.reset()

    def reset(self) -> None:
        self.val: list[np.ndarray] = []
        self.use_echo: bool | None = None            # None: not decided yet
        self.fallback_rows: tuple[np.ndarray, np.ndarray] | None = None
        self.fallback_kind = ""
        self.val_rsse = (float("nan"), float("nan"))

    def record(self, truth: TargetState, meas_a) -> None:
        order = np.argsort(truth.angles)
        self.val.append(np.stack([np.asarray(truth.angles)[order], np.sort(meas_a),
                                  np.asarray(truth.distances)[order]]))

    def prior(self) -> tuple[np.ndarray, np.ndarray]:
        """The echo-free rank prior (angles [rad], rho), (Q,) each."""
        if self.prior_rows is None:
            raise RuntimeError("the echo gate has no rank prior: build the tracker with "
                               "rfstudy.study.closed_loop.build_tracker")
        x = np.asarray(self.prior_rows, dtype=np.float64)
        return np.arctan2(x[..., 0], x[..., 1]), x[..., 2]

    def fallback(self) -> tuple[np.ndarray, np.ndarray]:
        """The echo-free prediction (angles [rad], rho) chosen by :meth:`decide` (before: the rank prior)."""
        return self.fallback_rows if self.fallback_rows is not None else self.prior()

    def candidates(self, v: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The two echo-free predictions fitted on training blocks ``v`` ``(B, 3, Q)``: ``prior``,
        the rank prior's angles at the blocks' mean true distance (right where the targets move
        far during inference, as on quick); ``scene``, the blocks' mean q-th target in angle
        order, angle and distance (right where they barely move, as on ci)."""
        rho = lambda d: distance_to_rho(np.asarray(d, float), **self.bounds)  # noqa: E731
        return {"prior": (self.prior()[0], np.full(self.n_targets, rho([v[:, 2].mean()])[0])),
                "scene": (v[:, 0].mean(0), rho(v[:, 2].mean(0)))}

    def decide(self) -> None:
        if not self.enabled or len(self.val) < 2:
            self.use_echo = True
            return
        v = np.asarray(self.val)                                       # (B, 3, Q)
        first, second = v[: len(v) // 2], v[len(v) // 2:]
        scores = {k: validation_rsse_deg(np.broadcast_to(a, second[:, 0].shape), second[:, 0])
                  for k, (a, _) in self.candidates(first).items()}
        best = min(scores, key=scores.get)
        self.fallback_rows = self.candidates(v)[best]
        self.fallback_kind = best
        self.val_rsse = (validation_rsse_deg(second[:, 1], second[:, 0]), scores[best])
        self.use_echo = bool(self.val_rsse[0] < self.val_rsse[1])

    def diagnostics(self) -> dict[str, float]:
        return {"echo_used": float(self.use_echo), "validation_rsse_subspace_deg": self.val_rsse[0],
                "validation_rsse_fallback_deg": self.val_rsse[1],
                "fallback_scene": float(self.fallback_kind == "scene")}

    def state_dict(self) -> dict[str, Any]:
        return {"prior_rows": _tensor(self.prior_rows), "val": _tensor(np.asarray(self.val).reshape(-1, 3, self.n_targets)),
                "use_echo": self.use_echo, "val_rsse": list(self.val_rsse), "fallback": _pair(self.fallback_rows),
                "fallback_kind": self.fallback_kind}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        self.prior_rows = _array(s["prior_rows"])
        self.val = list(_array(s["val"]))
        self.use_echo = s["use_echo"]
        self.val_rsse = tuple(float(v) for v in s["val_rsse"])
        self.fallback_rows = _unpair(s["fallback"])
        self.fallback_kind = str(s["fallback_kind"])
