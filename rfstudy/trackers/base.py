"""The small interface every tracker implements, so that one runner drives them all.

In block l of Algorithm 1 the runner

1. transmits with the tracker's beams and synthesises the echo R_l,
2. calls ``tracker.observe(obs)`` with R_l (and, in training blocks only, the true state of block l),
3. calls ``tracker.predict()`` for the next block's state (K samples; K = 1 for point estimators),
   which chooses the next beams (rfstudy.beams) and is scored against the truth of block l+1,
4. advances the scene and, in training blocks only, calls ``tracker.learn(truth_{l+1})``.

Every piece of state (models, optimisers, buffers, normalisers, generators) is returned by
``state_dict()`` as nested dicts/lists of torch tensors and Python scalars/strings only, so that
checkpoints load with ``torch.load(..., weights_only=True)``; numpy arrays go in as tensors
(``torch.from_numpy``) and numpy generator states as their ``bit_generator.state`` dicts.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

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


@dataclass(frozen=True)
class Prediction:
    """A tracker's prediction of the next block: K samples of the Q angles [rad] and distances [m]."""

    angles: np.ndarray              # (K, Q)
    distances: np.ndarray           # (K, Q)

    def __post_init__(self):
        a, d = np.atleast_2d(self.angles), np.atleast_2d(self.distances)
        if a.shape != d.shape:
            raise ValueError(f"angles {a.shape} and distances {d.shape} differ")
        object.__setattr__(self, "angles", a)
        object.__setattr__(self, "distances", d)

    @property
    def n_samples(self) -> int:
        return self.angles.shape[0]

    def point(self) -> TargetState:
        """The point estimate scored by the metrics: the sample mean in the state space of
        eq:state_pack_sincos (mean of sin, cos -> atan2; mean of distances)."""
        if self.n_samples == 1:
            return TargetState(self.angles[0], self.distances[0])
        theta = np.arctan2(np.sin(self.angles).mean(0), np.cos(self.angles).mean(0))
        return TargetState(theta, self.distances.mean(0))


class Tracker(ABC):
    """Base class of every method. Subclasses set ``name`` and ``keeps_identity``.

    ``keeps_identity``: True when output q is meant to be target q (DDPM, CNN, KF: scored by
    index); False for set estimators (MUSIC, ESPRIT: scored by optimal assignment).
    """

    name: ClassVar[str]
    keeps_identity: ClassVar[bool]

    def __init__(self, params, n_targets: int, *, seed: int):
        self.params = params
        self.n_targets = int(n_targets)
        self.seed = int(seed)

    @abstractmethod
    def observe(self, obs: Observation) -> None:
        """Take in block l's echo (and its true state in training blocks)."""

    @abstractmethod
    def predict(self) -> Prediction:
        """The next block's state, used for beam selection and scored against the truth."""

    def learn(self, next_truth: TargetState) -> None:
        """Training blocks only: the true state of block l+1 for a supervised step. Default: none."""

    def diagnostics(self) -> dict[str, float]:
        """Optional per-block scalars for the result table (e.g. training losses)."""
        return {}

    @abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """All mutable state, as tensors and Python scalars only (see the module docstring)."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned; afterwards the tracker continues bit for bit."""
