"""``python -m rfstudy ...``: see :mod:`rfstudy.cli`."""
import sys

from rfstudy.core import runtime

# before NumPy and torch load: one arithmetic on every x86-64 machine (rfstudy.core.runtime)
try:
    runtime.pin_arithmetic()
except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    sys.exit(2)

from rfstudy.cli import main  # noqa: E402

# guarded: Dask's worker processes are spawned and re-import the main module
if __name__ == "__main__":
    sys.exit(main())
