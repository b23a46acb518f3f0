"""Helper process for tests/test_resume.py: one closed-loop run through rfstudy.study.store.execute.

``python tests/store_worker.py ROOT METHOD [--profile ci] [--q 3] [--seed 0] [--delay S]
[--set KEY=VALUE ...]``

``--delay`` sleeps S seconds after every block (outside the loop, so the numbers do not change)
to give the test time to SIGKILL the process between two checkpoints.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# the package under test: RFSTUDY_SRC (a frozen copy, see tests/test_resume.py) or this checkout
sys.path.insert(0, os.environ.get("RFSTUDY_SRC") or str(Path(__file__).resolve().parent.parent))

from rfstudy.core import runtime

from rfstudy.study import store  # noqa: E402

from rfstudy.study import keys
from rfstudy.core.params import load, parse_overrides  # noqa: E402
from rfstudy.study.runner import ClosedLoop  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("root")
    ap.add_argument("method")
    ap.add_argument("--profile", default="ci")
    ap.add_argument("--q", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--delay", type=float, default=0.0)
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args(argv)
    params = load(a.profile, **parse_overrides("; ".join(a.set)))
    runtime.pin_arithmetic()             # as every study process: the arithmetic and the torch
    runtime.apply_torch_threads(params)  # threads of run.torch_threads (the reference's too)

    def make_loop(params, method, n_targets, seed):
        loop = ClosedLoop(params, method, n_targets, seed)
        if a.delay > 0:
            step = loop.step

            def slow_step():
                row = step()
                time.sleep(a.delay)
                return row
            loop.step = slow_step
        return loop

    # the run folder first, so a test can watch it for checkpoints
    print(f"run_dir={keys.run_dir(a.root, params, a.method, a.q, a.seed)}", flush=True)
    table = store.execute(make_loop, params=params, method=a.method, n_targets=a.q, seed=a.seed,
                          root=a.root, progress="log")
    print(f"status={table.attrs['store']['status']} rows={len(table)}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
