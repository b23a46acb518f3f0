"""``rfstudy.array`` is ``rfstudy.sim.array``: the stable import path that code outside the repository uses
(the same module object, so every name and every patch is shared)."""
import sys

from rfstudy.sim import array as _module

sys.modules[__name__] = _module
