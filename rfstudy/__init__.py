"""rfstudy: echo-conditioned DDPM multi-target tracking in RF sensing, a reproducible study.

Maths lives here; the story lives in ``notebooks/``. See README.md.
"""
__version__ = "0.1.0"

import os as _os

# The study's NumPy work is many small matrix products per block; OpenBLAS threading makes them up
# to 30x slower on a shared 2-core machine (measured: Scene.echo 26-67 ms vs 0.9 ms per call). This
# takes effect only if rfstudy is imported before NumPy; the Makefile and tests set it too.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
