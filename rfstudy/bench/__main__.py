"""``python -m rfstudy.bench NAME [args]``."""
import sys

from rfstudy.bench import main

sys.exit(main())
