"""``python -m rfstudy.bench NAME [args]``."""
import sys

from rfstudy.bench import main

# guarded: Dask's worker processes are spawned and re-import the main module
if __name__ == "__main__":
    sys.exit(main())
