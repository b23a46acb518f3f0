"""The one driver loop: observe -> predict -> learn, for any tracker over any source of blocks.

In block l a tracker (:class:`rfstudy.trackers.base.Tracker`)

1. ``observe``\\ s the block (R_l, X_l, beams, powers; the true state of block l in training blocks),
2. ``predict``\\ s the state of block l+1 (K samples),
3. in training blocks only, ``learn``\\ s from the true state of block l+1 (Algorithm 1 lines 20-27).

:func:`step` runs one block and times each call; :func:`run_blocks` runs a sequence of blocks
whose beams do not depend on the predictions (fixed beams, the notebooks' studies). The closed
loop of Algorithm 1 (:class:`rfstudy.study.closed_loop.ClosedLoop`), whose next beams follow from the
prediction, calls :func:`step` once per block.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Iterable, Iterator

from rfstudy.core.types import Observation, Prediction, TargetState


@dataclass(frozen=True)
class Step:
    """What one block of the loop produced: the prediction of block l+1 and the wall times."""

    prediction: Prediction | None   # None when the prediction was skipped
    time_observe_s: float
    time_predict_s: float
    time_learn_s: float

    @property
    def time_s(self) -> float:
        """observe + predict + learn [s]."""
        return self.time_observe_s + self.time_predict_s + self.time_learn_s


def step(tracker, obs: Observation, next_truth: TargetState, *, predict: bool = True) -> Step:
    """Block ``obs.block`` for ``tracker``: observe, predict (unless ``predict`` is False), and in
    training blocks (``obs.training``) learn from ``next_truth``, the true state of block l+1."""
    t0 = time.perf_counter()
    tracker.observe(obs)
    t1 = time.perf_counter()
    pred = tracker.predict() if predict else None
    t2 = time.perf_counter()
    if obs.training:
        tracker.learn(next_truth)
    t3 = time.perf_counter()
    return Step(pred, t1 - t0, t2 - t1, t3 - t2)


def run_blocks(tracker, blocks: Iterable[tuple[Observation, TargetState]], *,
               predict_training: bool = True) -> Iterator[tuple[Observation, TargetState, Step]]:
    """Drive ``tracker`` over ``(observation of block l, true state of block l+1)`` pairs in order,
    yielding ``(obs, next_truth, step)`` after each block. ``predict_training=False`` skips the
    predictions of training blocks (nothing else changes: predicting draws only from the tracker's
    own sampling generator)."""
    for obs, next_truth in blocks:
        yield obs, next_truth, step(tracker, obs, next_truth, predict=predict_training or not obs.training)
