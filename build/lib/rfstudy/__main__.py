"""``rfstudy ...`` / ``python -m rfstudy ...``: see :mod:`rfstudy.cli`."""
import sys

from rfstudy.core import runtime

runtime.pin_arithmetic_or_exit()   # before NumPy and torch load: one arithmetic on every x86-64 machine

from rfstudy.cli import main  # noqa: E402


def console() -> None:
    """The ``rfstudy`` console command (``[project.scripts]``): importing this module pinned the arithmetic."""
    sys.exit(main())


if __name__ == "__main__":   # guarded: Dask's worker processes are spawned and re-import the main module
    sys.exit(main())
