"""Process-wide settings, applied explicitly (``import rfstudy`` changes nothing).

Called by the CLI, the benchmarks, the notebooks' setup cell and tests/conftest.py.
"""
from __future__ import annotations

import os


def limit_threads(blas_threads: int | None = None) -> int:
    """Limit NumPy/SciPy's BLAS to ``blas_threads`` threads (default ``RFSTUDY_BLAS_THREADS`` or 1).

    The study's NumPy work is many small matrix products per block; BLAS threading makes them up
    to 30x slower on a shared 2-core machine (measured: Scene.echo 26-67 ms vs 0.9 ms per call).
    ``OPENBLAS_NUM_THREADS`` (set here if unset) works only before NumPy loads; threadpoolctl also
    limits an OpenBLAS that is already loaded. 0 leaves BLAS alone. torch's threads follow
    ``run.torch_threads``. Returns the limit applied (0: none).
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    n = int(os.environ.get("RFSTUDY_BLAS_THREADS", "1") if blas_threads is None else blas_threads)
    if n > 0:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=n, user_api="blas")
    return n


def apply_torch_threads(params) -> int:
    """Set this process's torch intra-op threads to a positive ``run.torch_threads`` (0 leaves
    torch's default); returns the value. The sequential study path, the notebook kernels and the
    cost benchmark call it, so in-process work computes with the threads a Dask worker would use."""
    n = int(params.run.torch_threads)
    if n > 0:
        import torch

        torch.set_num_threads(n)
    return n
