"""The named seed streams: every generator of the study is ``numpy.random.default_rng([seed, TAG, ...])``.

Common random numbers rest on these tags: the scene's evolution, the probing symbols and the
noise of a block are drawn from their own streams keyed by the scene seed (and the block l), so
every method sees the same trajectories, reflectivities, clutter and noise, and two methods'
echoes differ only through their beams. The values are fixed: changing one changes every table.

=============  =====================  ==================================================
tag            stream                 drawn by
=============  =====================  ==================================================
SCENE = 0      ``[seed, 0, 0]``       target evolution (rfstudy.sim.scene.Scene)
               ``[seed, 0, 1]``       clutter evolution (rfstudy.sim.scene.Scene)
SYMBOLS = 1    ``[seed, 1, l]``       probing symbols e_m[n] of block l
NOISE = 2      ``[seed, 2, l]``       receiver noise z[n] of block l
RANDOM_BEAMS   ``[seed, 3]``          the random initial beam set (system.initial_beams = random)
= 3            ``[seed, 3, l]``       the random beam policy's beams of block l+1 (beams.policy)
=============  =====================  ==================================================
"""
from __future__ import annotations

import numpy as np

SCENE = 0
SCENE_TARGETS = 0        # sub-stream of SCENE
SCENE_CLUTTER = 1        # sub-stream of SCENE
SYMBOLS = 1
NOISE = 2
RANDOM_BEAMS = 3


def stream(seed: int, tag: int, *keys: int) -> np.random.Generator:
    """``default_rng([seed, tag, *keys])``: the generator of one named stream."""
    return np.random.default_rng([int(seed), int(tag), *(int(k) for k in keys)])


def scene_generators(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The scene's own generators: targets ``[seed, 0, 0]`` and clutter ``[seed, 0, 1]``."""
    return stream(seed, SCENE, SCENE_TARGETS), stream(seed, SCENE, SCENE_CLUTTER)


def block_generators(seed: int, block: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The per-block generators of the probing symbols ``[seed, 1, l]`` and the noise ``[seed, 2, l]``."""
    return stream(seed, SYMBOLS, block), stream(seed, NOISE, block)


def random_beams_generator(seed: int, block: int | None = None) -> np.random.Generator:
    """``[seed, 3]`` (the random initial beam set) or ``[seed, 3, l]`` (the random policy in block l)."""
    return stream(seed, RANDOM_BEAMS) if block is None else stream(seed, RANDOM_BEAMS, block)
