"""Process-wide settings, applied explicitly (``import rfstudy`` changes nothing).

Called by the CLI, the benchmarks, the notebooks' setup cell and tests/conftest.py.

**One arithmetic on every x86-64 machine** (:func:`pin_arithmetic`). The closed loop turns a
last-bit difference of one matrix product into a different beam choice a few blocks later, so the
CPU's instruction set would otherwise show in the tables (measured: 2.3e-4 relative on a ci
number between an AVX-512 and an AVX2 machine). ``RFSTUDY_ARITHMETIC=portable`` (the default)
holds each library that allows it to one instruction path before it first computes:

=============================  ==================================  ===============================
variable                       value                               library, why
=============================  ==================================  ===============================
``ATEN_CPU_CAPABILITY``        ``avx2`` (``default`` without AVX2)  torch's own kernels: the AVX2
                                                                   build, not AVX-512's
``MKL_CBWR``                   ``AVX2``                            torch's BLAS (oneMKL): its
                                                                   reproducible AVX2 branch,
                                                                   identical on every Intel CPU
                                                                   with AVX2 (AVX-512 ones too);
                                                                   on other CPUs oneMKL runs its
                                                                   reproducible AUTO branch
``ONEDNN_MAX_CPU_ISA``         ``AVX2``                            oneDNN (torch's Conv1d)
``NPY_DISABLE_CPU_FEATURES``   ``X86_V4 AVX512_ICL AVX512_SPR``    NumPy's own SIMD loops
=============================  ==================================  ===============================

plus one torch thread per process (``run.torch_threads: 1`` in every profile). ``MKL_CBWR=COMPATIBLE``
would hold oneMKL to one path on every vendor's CPU too, but at half the matrix-multiply rate
(measured on an AMD EPYC: 18.5 against 34 GFLOP/s single-threaded, and a paper-size C-DDPM block
1.6x slower); the rounding difference it would remove is inside the measured spread below. A variable that
is already set is left as it is (so the spread measurement, ``tests/arithmetic_spread.py``, can
vary it). ``RFSTUDY_ARITHMETIC=native`` sets nothing: each library picks its fastest path, and
the last digits of learned methods' numbers then depend on the CPU. NumPy's OpenBLAS picks its
kernel by CPU (``OPENBLAS_CORETYPE``; left to the machine's environment on purpose, since some
machines set it to avoid a faulty kernel): the ci tolerances in tests/test_notebook_numbers.py are
set from the measured spread that such a change causes.
"""
from __future__ import annotations

import os

from rfstudy.core import envvars

ARITHMETIC_ENV = envvars.ARITHMETIC
ARITHMETIC_MODES = envvars.ARITHMETIC_MODES
ARITHMETIC_VARIABLES = ("ATEN_CPU_CAPABILITY", "MKL_CBWR", "ONEDNN_MAX_CPU_ISA", "NPY_DISABLE_CPU_FEATURES")


def cpu_flags() -> frozenset[str]:
    """The CPU's feature flags from ``/proc/cpuinfo`` (empty where there is none)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


def portable_settings(flags: frozenset[str] | None = None) -> dict[str, str]:
    """The variables of the portable arithmetic for a CPU with ``flags`` (default: this one's)."""
    flags = cpu_flags() if flags is None else flags
    return {
        "ATEN_CPU_CAPABILITY": "avx2" if {"avx2", "fma"} <= flags else "default",
        "MKL_CBWR": "AVX2",   # COMPATIBLE (SSE2, identical on any vendor) halves the matmul rate: 18.5 vs 34 GFLOP/s
        "ONEDNN_MAX_CPU_ISA": "AVX2",
        "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    }


def arithmetic_mode(environ=None) -> str:
    """``RFSTUDY_ARITHMETIC`` (``portable`` when unset); a bad value raises
    :class:`rfstudy.core.envvars.EnvironmentVariableError` (a ValueError) naming the variable."""
    return envvars.arithmetic(environ)


def pin_arithmetic(environ=None) -> dict[str, str]:
    """Apply the portable arithmetic (module docstring) to ``environ`` (default ``os.environ``) unless
    ``RFSTUDY_ARITHMETIC=native``; variables already set are kept. Effective for this process when
    called before NumPy and torch are imported (``python -m rfstudy``, ``python -m rfstudy.bench``,
    tests/conftest.py), and for every process started afterwards (notebook kernels, Dask workers).
    Returns :func:`arithmetic`."""
    environ = os.environ if environ is None else environ
    if arithmetic_mode(environ) == "portable":
        for name, value in portable_settings().items():
            environ.setdefault(name, value)
    return arithmetic(environ)


def arithmetic(environ=None) -> dict[str, str]:
    """The arithmetic settings in force: the mode and each variable's value ("" when unset). Part of
    every run's key and metadata, so a run computed under other settings is not taken for this one."""
    environ = os.environ if environ is None else environ
    return {"mode": arithmetic_mode(environ), **{k: environ.get(k, "") for k in ARITHMETIC_VARIABLES}}


def limit_threads(blas_threads: int | None = None) -> int:
    """Limit NumPy/SciPy's BLAS to ``blas_threads`` threads (default ``RFSTUDY_BLAS_THREADS`` or 1).

    The study's NumPy work is many small matrix products per block; BLAS threading makes them up
    to 30x slower on a shared 2-core machine (measured: Scene.echo 26-67 ms vs 0.9 ms per call).
    ``OPENBLAS_NUM_THREADS`` (set here if unset) works only before NumPy loads; threadpoolctl also
    limits an OpenBLAS that is already loaded. 0 leaves BLAS alone. torch's threads follow
    ``run.torch_threads``. Returns the limit applied (0: none).
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    retain_freed_memory()
    n = envvars.blas_threads() if blas_threads is None else int(blas_threads)   # a bad value: one message
    if n > 0:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=n, user_api="blas")
    return n


#: glibc's mallopt parameters (malloc.h) and the values :func:`retain_freed_memory` sets
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
HEAP_SETTINGS = {_M_MMAP_THRESHOLD: 32 << 20,   # blocks up to 32 MiB (glibc's maximum) from the heap
                 _M_TRIM_THRESHOLD: 1 << 30,    # the heap's free top returned to the OS above 1 GiB only
                 _M_TOP_PAD: 64 << 20}          # and grown 64 MiB at a time


def retain_freed_memory() -> bool:
    """Keep freed memory in this process's heap instead of returning it to the OS (glibc only;
    elsewhere nothing changes). By default glibc maps every block above 128 KiB afresh and unmaps it
    when freed, so each new tensor of a few MB (Adam's ``sqrt(v)`` of the VAE's 1M-weight layers,
    every step's activations and gradients) page-faults on its first touch. Measured on the online
    VAE update of the quick profile (8 steps of batch 64, one torch thread): 163 -> 120 ms per
    block, the ELBO bit-identical (the arithmetic is the same; only where the memory comes from
    changes). The process keeps its peak heap (a few hundred MB for a run). Returns whether the
    settings took."""
    import ctypes
    import platform

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    return all(mallopt(k, v) == 1 for k, v in HEAP_SETTINGS.items())


def apply_torch_threads(params) -> int:
    """Set this process's torch intra-op threads to a positive ``run.torch_threads`` (0 leaves
    torch's default); returns the value. The sequential study path, the notebook kernels and the
    cost benchmark call it, so in-process work computes with the threads a Dask worker would use."""
    n = int(params.run.torch_threads)
    if n > 0:
        import torch

        torch.set_num_threads(n)
    return n


def pin_arithmetic_or_exit() -> None:
    """:func:`pin_arithmetic` for a command's entry point (``python -m rfstudy``, ``python -m
    rfstudy.bench``), before NumPy and torch load: a bad ``RFSTUDY_ARITHMETIC`` is one line on
    stderr and exit status 2."""
    import sys

    try:
        pin_arithmetic()
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
