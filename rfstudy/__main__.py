"""``python -m rfstudy ...``: see :mod:`rfstudy.cli`."""
import sys

from rfstudy.cli import main

sys.exit(main())
