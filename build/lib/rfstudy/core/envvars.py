"""The ``RFSTUDY_*`` environment variables the library reads, checked in one place.

:func:`check` validates every variable of :data:`VARIABLES` that is set and raises
:class:`EnvironmentVariableError` (a :class:`rfstudy.core.params.ParamsError`, so the command line
prints it as the one line ``error: environment: variable 'NAME': ...`` and exits 2, as it does for
a bad profile key) on the first bad one. ``python -m rfstudy`` calls it before anything else runs
(before BLAS is limited, a profile is loaded or a cluster starts); the library's own readers of
a variable parse it with the same functions, so a notebook kernel or a test that sets a bad value
gets the same message instead of a traceback or a silently ignored value.

========================  ========================================================================
``RFSTUDY_BLAS_THREADS``  BLAS threads of every study process (rfstudy.core.runtime): an integer in
                          [0, 1024]; 0 leaves BLAS alone; unset: 1
``RFSTUDY_EXECUTOR``      overrides ``run.executor``: ``dask`` | ``sequential`` (empty: unset)
``RFSTUDY_SCHEDULER``     a Dask scheduler address (set by ``regenerate`` for its kernels): empty or
                          the form ``run.scheduler`` takes (:func:`rfstudy.core.checks.scheduler_problem`)
``RFSTUDY_MEMORY_BYTES``  the machine's memory for the memory estimate (rfstudy.core.budget): a whole
                          number of bytes (``4294967296`` or ``4.5e9``) in [1 MiB, 1 EiB]
``RFSTUDY_FORCE``         recompute runs (rfstudy.study.store): ``0``/``false``/``no`` (off),
                          ``1``/``true``/``yes`` (always) or a token of up to 128 letters, digits
                          and ``_ . : + -`` (once per token, set by ``regenerate --force``)
``RFSTUDY_PROGRESS``      progress display (rfstudy.core.progress): ``bar`` | ``log`` | ``off``
``RFSTUDY_ARITHMETIC``    ``portable`` | ``native`` (rfstudy.core.runtime.arithmetic_mode, which
                          ``python -m rfstudy`` also applies before NumPy loads)
========================  ========================================================================

Variables that only the test suite reads (``RFSTUDY_CI_RESULTS``, ``RFSTUDY_SRC``, ``RFSTUDY_BROWSER``) are not the
library's and are not checked here.
"""
from __future__ import annotations

import math
import os
import re
from typing import Callable, Mapping

from rfstudy.core.checks import ParamsError, scheduler_problem, short

BLAS_THREADS = "RFSTUDY_BLAS_THREADS"
EXECUTOR = "RFSTUDY_EXECUTOR"
SCHEDULER = "RFSTUDY_SCHEDULER"
MEMORY_BYTES = "RFSTUDY_MEMORY_BYTES"
FORCE = "RFSTUDY_FORCE"
PROGRESS = "RFSTUDY_PROGRESS"
ARITHMETIC = "RFSTUDY_ARITHMETIC"

TEST_ONLY = ("RFSTUDY_CI_RESULTS", "RFSTUDY_SRC", "RFSTUDY_BROWSER")   # read by the test suite, not by the library

BLAS_RANGE = (0, 1024)
MEMORY_RANGE = (1 << 20, 1 << 60)
PROGRESS_MODES = ("bar", "log", "off")
ARITHMETIC_MODES = ("portable", "native")   # rfstudy.core.runtime.pin_arithmetic
EXECUTORS = ("dask", "sequential")   # where closed-loop runs execute (rfstudy.study.executor, run.executor)
FORCE_OFF, FORCE_ALWAYS = ("0", "false", "no"), ("1", "true", "yes")
FORCE_TOKEN = re.compile(r"[A-Za-z0-9_.:+-]{1,128}")


class EnvironmentVariableError(ParamsError):
    """A bad value of an ``RFSTUDY_*`` variable; the message names the variable."""

    def __init__(self, name: str, message: str):
        ValueError.__init__(self, f"environment: variable '{name}': {message}")
        self.source, self.key = "environment", name


def _got(raw: str) -> str:
    return f"got {short(raw)}"


def blas_threads(environ: Mapping[str, str] | None = None) -> int:
    """``RFSTUDY_BLAS_THREADS`` as an integer (1 when unset)."""
    raw = (os.environ if environ is None else environ).get(BLAS_THREADS)
    if raw is None:
        return 1
    lo, hi = BLAS_RANGE
    try:
        n = int(raw.strip())
    except ValueError:
        n = None
    if n is None or not lo <= n <= hi:
        raise EnvironmentVariableError(BLAS_THREADS, f"must be an integer in [{lo}, {hi}] (0 leaves BLAS "
                                                     f"alone), {_got(raw)}")
    return n


def executor(environ: Mapping[str, str] | None = None) -> str:
    """``RFSTUDY_EXECUTOR`` stripped ("" when unset or empty)."""
    raw = (os.environ if environ is None else environ).get(EXECUTOR, "")
    name = raw.strip()
    if name and name not in EXECUTORS:
        raise EnvironmentVariableError(EXECUTOR, f"must be one of {', '.join(EXECUTORS)} (or empty), {_got(raw)}")
    return name


def scheduler(environ: Mapping[str, str] | None = None) -> str:
    """``RFSTUDY_SCHEDULER`` stripped ("" when unset or empty)."""
    raw = (os.environ if environ is None else environ).get(SCHEDULER, "")
    problem = scheduler_problem(raw.strip())
    if problem:
        raise EnvironmentVariableError(SCHEDULER, problem)
    return raw.strip()


def memory_bytes(environ: Mapping[str, str] | None = None) -> int | None:
    """``RFSTUDY_MEMORY_BYTES`` as a number of bytes (None when unset or empty)."""
    raw = (os.environ if environ is None else environ).get(MEMORY_BYTES, "")
    if not raw.strip():
        return None
    lo, hi = MEMORY_RANGE
    try:
        value = float(raw.strip())
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value == int(value) and lo <= value <= hi):
        raise EnvironmentVariableError(MEMORY_BYTES, f"must be a whole number of bytes from {lo} (1 MiB) "
                                                     f"to 2**60 (1 EiB), e.g. 4294967296 or 4.5e9, {_got(raw)}")
    return int(value)


def force(environ: Mapping[str, str] | None = None) -> str:
    """``RFSTUDY_FORCE`` stripped: "" (off, also for 0/false/no), 1/true/yes, or a token."""
    raw = (os.environ if environ is None else environ).get(FORCE, "")
    value = raw.strip()
    if value.lower() in FORCE_OFF:
        return ""
    if value and not FORCE_TOKEN.fullmatch(value):
        raise EnvironmentVariableError(FORCE, f"must be 0, 1 or a token of up to 128 letters, digits and "
                                              f"_ . : + -, {_got(raw)}")
    return value


def progress(environ: Mapping[str, str] | None = None) -> str:
    """``RFSTUDY_PROGRESS`` stripped and lower-cased ("" when unset or empty)."""
    raw = (os.environ if environ is None else environ).get(PROGRESS, "")
    mode = raw.strip().lower()
    if mode and mode not in PROGRESS_MODES:
        raise EnvironmentVariableError(PROGRESS, f"must be one of {', '.join(PROGRESS_MODES)} (or empty), "
                                                 f"{_got(raw)}")
    return mode


def arithmetic(environ: Mapping[str, str] | None = None) -> str:
    """``RFSTUDY_ARITHMETIC``: ``portable`` (also when unset or empty) or ``native`` (rfstudy.core.runtime)."""
    env = os.environ if environ is None else environ
    raw = env.get(ARITHMETIC, "")
    mode = raw.strip().lower() or "portable"
    if mode not in ARITHMETIC_MODES:
        raise EnvironmentVariableError(ARITHMETIC, f"must be one of {', '.join(ARITHMETIC_MODES)} "
                                                   f"(or empty), {_got(raw)}")
    return mode


#: every variable the library reads, with its parser (each raises EnvironmentVariableError)
VARIABLES: dict[str, Callable[[Mapping[str, str] | None], object]] = {
    BLAS_THREADS: blas_threads, EXECUTOR: executor, SCHEDULER: scheduler, MEMORY_BYTES: memory_bytes,
    FORCE: force, PROGRESS: progress, ARITHMETIC: arithmetic,
}


def check(environ: Mapping[str, str] | None = None) -> None:
    """Validate every variable of :data:`VARIABLES` (in that order); raise on the first bad one."""
    env = os.environ if environ is None else environ
    for parse in VARIABLES.values():
        parse(env)
