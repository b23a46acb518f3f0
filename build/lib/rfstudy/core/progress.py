"""Progress of long closed-loop runs: a tqdm bar on a terminal, a readable log line otherwise.

One :class:`RunProgress` per run (method, Q, seed). On an interactive terminal it draws a tqdm
bar ``ddpm Q=9 s=0 | 250/5000 [01:10<22:10, 3.57block/s]``. When the stream is not a terminal
(papermill, CI, ``nohup ... > log``) a bar would fill the log with carriage returns, so it writes
one plain line every ``every`` blocks instead::

    [ddpm Q=9 seed=0] block 250/5000 (5.0%)  3.57 blocks/s  elapsed 0:01:10  ETA 0:22:10

The mode is picked by ``mode="auto"`` (bar on a TTY, log lines otherwise); the environment
variable ``RFSTUDY_PROGRESS`` (``bar`` | ``log`` | ``off``) overrides ``auto``.
"""
from __future__ import annotations

import sys
import time
from datetime import timedelta
from typing import TextIO

MIN_LOG_INTERVAL_S = 10.0   # log mode: automatic lines at most this often...
HEARTBEAT_S = 120.0         # ...and at least this often on long runs

_MODES = ("auto", "bar", "log", "off")


def hms(seconds: float) -> str:
    """Seconds as H:MM:SS (``?`` for nan or inf)."""
    if seconds != seconds or seconds == float("inf"):  # nan or inf
        return "?"
    return str(timedelta(seconds=int(round(seconds))))


def resolve_mode(mode: str = "auto", stream: TextIO | None = None) -> str:
    """``bar``, ``log`` or ``off`` for the requested ``mode`` and output ``stream``."""
    if mode not in _MODES:
        raise ValueError(f"unknown progress mode {mode!r}; known: {_MODES}")
    if mode == "auto":
        from rfstudy.core import envvars  # a bad RFSTUDY_PROGRESS: one message naming it

        env = envvars.progress()
        if env:
            return env
        stream = stream if stream is not None else sys.stderr
        isatty = getattr(stream, "isatty", None)
        return "bar" if (isatty is not None and isatty()) else "log"
    return mode


class RunProgress:
    """Progress of one run over blocks ``initial..total``.

    Parameters
    ----------
    total : int
        L, the number of blocks of the run.
    label : str
        What the run is, e.g. ``"ddpm Q=9 seed=0"``.
    initial : int, keyword-only
        Blocks already done (a resumed run starts its bar and its rate there).
    mode : str, keyword-only
        ``auto`` | ``bar`` | ``log`` | ``off`` (see the module docstring).
    every : int or None, keyword-only
        Log-line interval in blocks; default: about 10 lines per run, but (automatic interval
        only) no closer than ``MIN_LOG_INTERVAL_S`` apart, and at least one line every
        ``HEARTBEAT_S`` on long runs; the last block always gets its line.
    stream : text stream, keyword-only
        Where to write; default ``sys.stderr``.
    unit : str, keyword-only
        What is counted: ``block`` (a run's blocks) or ``run`` (a study's runs, rfstudy.study.executor).
    """

    def __init__(self, total: int, label: str, *, initial: int = 0, mode: str = "auto",
                 every: int | None = None, stream: TextIO | None = None, unit: str = "block"):
        self.total, self.label, self.initial = int(total), str(label), int(initial)
        self.unit = str(unit)
        self.stream = stream if stream is not None else sys.stderr
        self.mode = resolve_mode(mode, self.stream)
        self.every = max(1, int(every) if every else max(1, self.total // 10))
        self._min_gap = 0.0 if every else MIN_LOG_INTERVAL_S    # short runs: a few lines, not ten
        self._last_line = time.perf_counter()
        self.n = self.initial
        self._t0 = time.perf_counter()
        self._bar = None
        if self.mode == "bar":
            from tqdm.auto import tqdm

            self._bar = tqdm(total=self.total, initial=self.initial, desc=self.label, unit=self.unit,
                             file=self.stream, dynamic_ncols=True, leave=True,
                             bar_format="{desc} |{bar}| {n_fmt}/{total_fmt} " + self.unit +
                                        " [{elapsed}<{remaining}, {rate_fmt}]{postfix}")

    # ---------------------------------------------------------------------------------------
    @property
    def rate(self) -> float:
        """Blocks per second since this process started the run (resumed blocks excluded)."""
        dt = time.perf_counter() - self._t0
        done = self.n - self.initial
        return done / dt if dt > 0 and done > 0 else float("nan")

    def line(self, note: str = "") -> str:
        """The one-line status used in log mode (``note`` appended, e.g. the run just finished)."""
        rate = self.rate
        eta = (self.total - self.n) / rate if rate == rate and rate > 0 else float("nan")
        pct = 100.0 * self.n / self.total if self.total else 100.0
        return (f"[{self.label}] {self.unit} {self.n}/{self.total} ({pct:.1f}%)  "
                f"{rate:.3g} {self.unit}s/s  elapsed {hms(time.perf_counter() - self._t0)}  ETA {hms(eta)}"
                + (f"  {note}" if note else ""))

    def update(self, n: int = 1, note: str = "") -> None:
        """``n`` more blocks (or runs) are done; ``note`` is shown with the bar or the log line."""
        self.n += int(n)
        if self._bar is not None:
            if note:
                self._bar.set_postfix_str(note, refresh=False)
            self._bar.update(n)
        elif self.mode == "log":
            now = time.perf_counter()
            gap = now - self._last_line
            if (self.n >= self.total or (self.n % self.every == 0 and gap >= self._min_gap)
                    or gap >= HEARTBEAT_S):
                print(self.line(note), file=self.stream, flush=True)
                self._last_line = now

    def write(self, message: str) -> None:
        """A message that does not break the bar (shown even in ``off`` mode)."""
        if self._bar is not None:
            self._bar.write(message, file=self.stream)
        else:
            print(message, file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> "RunProgress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
