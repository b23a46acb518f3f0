"""The shared data types at the bottom of the layers (simulator -> estimators/trackers -> loop ->
evaluation): what one block of Algorithm 1 hands to a tracker and what a tracker hands back.

They import nothing from the library, so the simulator (``rfstudy.sim.scene``), the estimators
(``rfstudy.estimators.doa``), the trackers and the loop all depend on this module and never on each other
upwards. ``rfstudy.trackers.base`` re-exports them for trackers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TargetState:
    """Angles [rad] and distances [m] of the Q targets in one block, each ``(Q,)``."""

    angles: np.ndarray
    distances: np.ndarray


@dataclass(frozen=True)
class Observation:
    """What the base station has at the end of block l."""

    block: int                      # l, 0-based
    echo: np.ndarray                # R_l, complex (N_r, N)
    transmit: np.ndarray            # X_l, complex (N_t, N)
    beams: np.ndarray               # codebook indices of the M_s beams used, (M_s,)
    powers: np.ndarray              # their powers in watts, (M_s,)
    training: bool                  # l < L_train
    truth: TargetState | None       # the true state of block l; None in inference blocks


#: how a prediction's K samples become the point the metrics score (Prediction.rule)
POINT_RULES = ("mean", "median")


@dataclass(frozen=True)
class Prediction:
    """A tracker's prediction of the next block: K samples of the Q angles [rad] and distances [m].

    ``rule`` is how :meth:`point` reads the samples: ``mean`` (the sample mean, every method of the
    paper) or ``median`` (per target, the median angle and the median distance: ``ddpm_plus.point``).
    """

    angles: np.ndarray              # (K, Q)
    distances: np.ndarray           # (K, Q)
    rule: str = "mean"

    def __post_init__(self):
        a, d = np.atleast_2d(self.angles), np.atleast_2d(self.distances)
        if a.shape != d.shape:
            raise ValueError(f"angles {a.shape} and distances {d.shape} differ")
        object.__setattr__(self, "angles", a)
        object.__setattr__(self, "distances", d)
        if self.rule not in POINT_RULES:
            raise ValueError(f"unknown point rule {self.rule!r}; known: {POINT_RULES}")

    @property
    def n_samples(self) -> int:
        return self.angles.shape[0]

    def point(self) -> TargetState:
        """The point estimate scored by the metrics, by :attr:`rule`: :meth:`sample_mean` or
        :meth:`sample_median`."""
        return self.sample_median() if self.rule == "median" else self.sample_mean()

    def sample_mean(self) -> TargetState:
        """The sample mean in the state space of eq:state_pack_sincos (mean of sin, cos -> atan2;
        mean of distances)."""
        if self.n_samples == 1:
            return TargetState(self.angles[0], self.distances[0])
        theta = np.arctan2(np.sin(self.angles).mean(0), np.cos(self.angles).mean(0))
        return TargetState(theta, self.distances.mean(0))

    def sample_median(self) -> TargetState:
        """Per target, the median of the K angles and the median of the K distances (the angles of
        a front sector, in (-pi/2, pi/2); a sample beyond it only counts as one more extreme)."""
        if self.n_samples == 1:
            return TargetState(self.angles[0], self.distances[0])
        return TargetState(np.median(self.angles, axis=0), np.median(self.distances, axis=0))
