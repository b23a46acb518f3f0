"""``python -m rfstudy.bench NAME [args]``."""
import sys

from rfstudy.core import runtime

# before NumPy and torch load: the study's arithmetic (rfstudy.core.runtime), so a benchmark measures
# the kernels the study computes with
try:
    runtime.pin_arithmetic()
except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    sys.exit(2)

from rfstudy.bench import main  # noqa: E402

# guarded: Dask's worker processes are spawned and re-import the main module
if __name__ == "__main__":
    sys.exit(main())
