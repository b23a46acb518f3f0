"""``python -m rfstudy ...``: see :mod:`rfstudy.cli`."""
import sys

from rfstudy.cli import main

# guarded: Dask's worker processes are spawned and re-import the main module
if __name__ == "__main__":
    sys.exit(main())
