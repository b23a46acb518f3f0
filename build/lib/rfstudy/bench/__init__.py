"""Benchmarks: ``python -m rfstudy.bench NAME [args]`` runs ``rfstudy/bench/NAME.py:main(argv)``;
``python -m rfstudy.bench all`` runs every benchmark module found here, with no arguments.

Speed claims are ratios measured in one run (vectorised against a plain reference loop, or
achieved against measured matmul FLOP/s), so they hold across machines.
"""
from __future__ import annotations

import importlib
import pkgutil
import sys
import time
from pathlib import Path


def wall_times(fn, repeats: int, *, sync=None) -> np.ndarray:
    """Wall-clock seconds of ``repeats`` calls of ``fn()`` (``sync()`` before and after each, e.g.
    a CUDA synchronise). Every benchmark takes its best-of / median from these."""
    import numpy as np   # not at import time: ``python -m rfstudy.bench`` pins the arithmetic first

    times = np.empty(max(1, int(repeats)))
    for i in range(times.size):
        if sync is not None:
            sync()
        t0 = time.perf_counter()
        fn()
        if sync is not None:
            sync()
        times[i] = time.perf_counter() - t0
    return times


def names() -> list[str]:
    """The benchmark modules of this package, sorted."""
    return sorted(m.name for m in pkgutil.iter_modules([str(Path(__file__).parent)])
                  if not m.name.startswith("_"))


def describe(name: str) -> str:
    """The first line of benchmark ``name``'s module docstring (read from the file, not imported)."""
    import ast

    doc = ast.get_docstring(ast.parse((Path(__file__).parent / f"{name}.py").read_text())) or ""
    import re

    first = re.sub(r":\w+:`~?([^`]+)`", r"\1", " ".join(doc.split("\n\n")[0].split()).replace("``", ""))
    return first.split(". ")[0].split("; ")[0].split(", measured in")[0].rstrip(".")


def run(name: str, argv: list[str] | None = None):
    """Run benchmark ``name`` with ``argv``; ``all`` runs each in turn. Unknown names raise ValueError."""
    if name == "all":
        for n in names():
            print(f"== {n} ==", flush=True)
            importlib.import_module(f"rfstudy.bench.{n}").main([])
        return 0
    if name not in names():
        raise ValueError(f"unknown benchmark {name!r}; known: {', '.join(names())}, all")
    return importlib.import_module(f"rfstudy.bench.{name}").main(list(argv or []))


def main(argv: list[str] | None = None) -> int:
    from rfstudy.core.runtime import limit_threads

    limit_threads()
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        width = max(map(len, names()))
        print("usage: python -m rfstudy.bench NAME [args] | all   (NAME --help: its own options)\n\nbenchmarks:\n"
              + "\n".join(f"  {n:<{width}}  {describe(n)}" for n in names()))
        return 0 if argv else 2
    try:
        rc = run(argv[0], argv[1:])
    except ValueError as exc:
        print(f"rfstudy.bench: {exc}", file=sys.stderr)
        return 2
    return int(rc or 0)
