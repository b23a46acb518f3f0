"""Bit-identity of two results folders: every table of A's ``tables/`` against B's.

``python -m rfstudy.bench compare A B [--tables NAME ...]``

A and B are results folders (``results/<profile>/``) or their ``tables/`` folders. Every
``*.parquet`` and ``*.csv`` present in either is compared: same columns, same number of rows,
and every column exactly equal (NaN equal to NaN), except wall-clock columns (``time_*``, and
:data:`WALL_CLOCK`). Sidecar ``*.json`` files (metadata, summaries) are not compared. Prints one line per
table and exits 0 when all are identical, 1 otherwise (2 on a bad folder).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

SUFFIXES = (".parquet", ".csv")


#: wall-clock columns that are not named time_*: the run's wall time and notebook 03's sampler timing
WALL_CLOCK = ("wall_s", "seconds")


def _is_time(column: str) -> bool:
    return column.startswith("time_") or column in WALL_CLOCK


def _tables_dir(path) -> Path:
    p = Path(path)
    return p / "tables" if (p / "tables").is_dir() else p


def _read(path: Path) -> pd.DataFrame:
    return pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)


def _equal(a: pd.Series, b: pd.Series) -> bool:
    if a.dtype.kind in "fc" or b.dtype.kind in "fc":
        x, y = a.to_numpy(), b.to_numpy()
        try:
            return bool(np.array_equal(x.astype(complex if "c" in (a.dtype.kind, b.dtype.kind) else float),
                                       y.astype(complex if "c" in (a.dtype.kind, b.dtype.kind) else float),
                                       equal_nan=True))
        except (TypeError, ValueError):
            return False
    return bool(a.astype(str).reset_index(drop=True).equals(b.astype(str).reset_index(drop=True)))


def compare_table(a: Path, b: Path) -> list[str]:
    """The differences between two tables (empty when identical outside the ``time_*`` columns)."""
    ta, tb = _read(a), _read(b)
    problems = []
    ca = [c for c in ta.columns if not _is_time(c)]
    cb = [c for c in tb.columns if not _is_time(c)]
    if ca != cb:
        only_a, only_b = sorted(set(ca) - set(cb)), sorted(set(cb) - set(ca))
        problems.append(f"columns differ (only in A: {only_a}, only in B: {only_b}, order same: {set(ca) == set(cb)})")
    if len(ta) != len(tb):
        problems.append(f"{len(ta)} rows vs {len(tb)}")
        return problems
    for c in ca:
        if c in tb.columns and not _equal(ta[c], tb[c]):
            x, y = ta[c].astype(str).to_numpy(), tb[c].astype(str).to_numpy()
            first = int(np.flatnonzero(x != y)[0]) if (x != y).any() else -1
            problems.append(f"column {c!r} differs" + (f" (first at row {first}: {x[first]} vs {y[first]})"
                                                       if first >= 0 else ""))
    return problems


def compare_dirs(a, b, names=None) -> dict[str, list[str]]:
    """``{table file name: differences}`` for every table in either folder (or only ``names``)."""
    da, db = _tables_dir(a), _tables_dir(b)
    for d in (da, db):
        if not d.is_dir():
            raise FileNotFoundError(f"no tables folder {d}")
    files = sorted({p.name for d in (da, db) for p in d.iterdir() if p.suffix in SUFFIXES})
    if names:
        files = [f for f in files if Path(f).stem in names or f in names]
    out = {}
    for f in files:
        pa, pb = da / f, db / f
        if not pa.exists() or not pb.exists():
            out[f] = [f"only in {'B' if not pa.exists() else 'A'}"]
        else:
            out[f] = compare_table(pa, pb)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rfstudy.bench compare", description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--tables", nargs="*", default=None, help="only these tables (file stems)")
    if argv is not None and not argv:      # `python -m rfstudy.bench all`: nothing to compare
        print("compare: needs two results folders (skipped)")
        return 0
    args = ap.parse_args(argv)
    try:
        result = compare_dirs(args.a, args.b, args.tables)
    except FileNotFoundError as exc:
        print(f"compare: {exc}", file=sys.stderr)
        return 2
    bad = 0
    for name, problems in result.items():
        print(f"{'identical' if not problems else 'DIFFERENT'}  {name}" + ("" if not problems else ": " + "; ".join(problems)))
        bad += bool(problems)
    print(f"{len(result) - bad} of {len(result)} tables identical (time_* columns excluded)")
    return 0 if result and not bad else 1
