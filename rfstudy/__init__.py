"""rfstudy: echo-conditioned DDPM multi-target tracking in RF sensing, a reproducible study.

Maths lives here; the story lives in ``notebooks/``. See README.md.
"""
__version__ = "0.1.0"

import os as _os

# The study's NumPy work is many small matrix products per block; BLAS threading makes them up to
# 30x slower on a shared 2-core machine (measured: Scene.echo 26-67 ms vs 0.9 ms per call). The
# environment variable works only before NumPy loads; threadpoolctl also limits an OpenBLAS that a
# notebook has already loaded. RFSTUDY_BLAS_THREADS=<n> chooses another limit (0: leave BLAS alone).
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
_blas_threads = int(_os.environ.get("RFSTUDY_BLAS_THREADS", "1"))
if _blas_threads > 0:
    from threadpoolctl import threadpool_limits as _limits

    # NumPy/SciPy's OpenBLAS only; torch's MKL/OpenMP threads follow run.torch_threads
    _limits(limits=_blas_threads, user_api="blas")
