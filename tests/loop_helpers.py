"""Helpers shared by the store and resume tests."""
from __future__ import annotations


class Killed(Exception):
    """Raised by a loop built by :func:`dying_loops`, as if the process had died."""


def dying_loops(loop_cls, after: int):
    """A ``make_loop(params, method, n_targets, seed)`` for rfstudy.study.store.execute whose loop
    raises :class:`Killed` once ``after`` blocks are done."""
    def make(params, method, n_targets, seed):
        loop = loop_cls(params, method, n_targets, seed)
        step = loop.step

        def dying_step():
            if loop.block >= after:
                raise Killed
            return step()
        loop.step = dying_step
        return loop
    return make
