"""The small interface every tracker implements, so that one runner drives them all.

In block l of Algorithm 1 the runner

1. transmits with the tracker's beams and synthesises the echo R_l,
2. calls ``tracker.observe(obs)`` with R_l (and, in training blocks only, the true state of block l),
3. calls ``tracker.predict()`` for the next block's state (K samples; K = 1 for point estimators),
   which chooses the next beams (rfstudy.estimators.beams) and is scored against the truth of block l+1,
4. advances the scene and, in training blocks only, calls ``tracker.learn(truth_{l+1})``.

Every piece of state (models, optimisers, buffers, normalisers, generators) is returned by
``state_dict()`` as nested dicts/lists of torch tensors and Python scalars/strings only, so that
checkpoints load with ``torch.load(..., weights_only=True)``; numpy arrays go in as tensors
(``torch.from_numpy``) and numpy generator states as their ``bit_generator.state`` dicts.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

# the shared types live at the bottom layer (rfstudy.core.types); re-exported for trackers
from rfstudy.core.types import Observation, Prediction, TargetState

__all__ = ["Observation", "Prediction", "TargetState", "Tracker"]


class Tracker(ABC):
    """Base class of every method. Subclasses set ``name`` and ``keeps_identity``.

    ``keeps_identity``: True when output q is meant to be target q (DDPM, CNN, KF: scored by
    index); False for set estimators (MUSIC, ESPRIT: scored by optimal assignment).
    """

    name: ClassVar[str]
    keeps_identity: ClassVar[bool]
    # The method-specific parameter sections (or dotted keys) this tracker reads, beyond the
    # sections every method reads (system, scene, clutter, beams, doa, metrics, ...). The store
    # derives from these which parameter changes re-key which runs (rfstudy.study.keys.section_readers).
    sections: ClassVar[frozenset[str]] = frozenset()
    # A reference that is given the true state of every block, inference included (genie_cv):
    # not a method one could field; the closed loop passes Observation.truth in every block.
    uses_truth: ClassVar[bool] = False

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
