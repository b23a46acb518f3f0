"""``rfstudy.echo`` is ``rfstudy.sim.echo``: the stable import path that code outside the repository uses
(the same module object, so every name and every patch is shared)."""
import sys

from rfstudy.sim import echo as _module

sys.modules[__name__] = _module
