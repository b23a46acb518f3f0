"""``python -m rfstudy.bench NAME [args]``."""
import sys

from rfstudy.core import runtime

runtime.pin_arithmetic_or_exit()   # the study's arithmetic, so a benchmark measures the kernels the study computes with

from rfstudy.bench import main  # noqa: E402

if __name__ == "__main__":   # guarded: Dask's worker processes are spawned and re-import the main module
    sys.exit(main())
