"""``rfstudy.doa`` is ``rfstudy.estimators.doa``: the stable import path that code outside the repository uses
(the same module object, so every name and every patch is shared)."""
import sys

from rfstudy.estimators import doa as _module

sys.modules[__name__] = _module
