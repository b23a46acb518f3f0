"""A run's key fingerprints the code that run computes with (rfstudy.study.keys.run_code_version): an
edit elsewhere reuses its cached result, an edit of the simulator or the loop recomputes every run.

The edits are real: a copy of the package is edited and the keys are computed in fresh processes
that import the copy."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

from rfstudy.study import keys

REPO = Path(__file__).resolve().parent.parent
METHODS = ["kf", "music", "ddpm", "ddpm_plus", "stonesoup_gnn"]
KEYS = f"""
import json
from rfstudy.study import keys
from rfstudy.core.params import load
p = load("ci")
print(json.dumps({{m: keys.run_key(p, m, 3, 0) for m in {METHODS!r}}}))
"""


def keys_of(root: Path) -> dict[str, str]:
    out = subprocess.run([sys.executable, "-c", KEYS], cwd=root, capture_output=True, text=True,
                         env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(root)})
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def edit(root: Path, module: str) -> None:
    path = root / (module.replace(".", "/") + ".py")
    path.write_text(path.read_text() + "\n# an edit\n")


def test_what_a_run_computes_with():
    for m in METHODS:
        mods = set(keys.run_modules(m))
        assert {"rfstudy.study.closed_loop", "rfstudy.sim.scene", "rfstudy.sim.echo", "rfstudy.study.loop", "rfstudy.estimators.beams",
                "rfstudy.estimators.metrics"} <= mods, m
        assert not {mod for mod in mods if mod.startswith(("rfstudy.plots", "rfstudy.bench"))}, m
        assert not mods & {"rfstudy.cli", "rfstudy.study.notebooks", "rfstudy.study.sweep", "rfstudy.study.runner",
                           "rfstudy.study.store", "rfstudy.study.executor", "rfstudy.study.diagnostics"}, m
    assert "rfstudy.trackers.learned" not in keys.run_modules("kf")
    assert "rfstudy.trackers.kalman" not in keys.run_modules("ddpm")
    assert {"rfstudy.study.pretraining", "rfstudy.trackers.plus.tracker"} <= set(keys.run_modules("ddpm_plus"))
    assert not {m for m in keys.run_modules("kf") if m.startswith(("rfstudy.trackers.plus", "rfstudy.study.pretraining"))}
    # an unregistered method keys on every tracker module
    assert {"rfstudy.trackers.learned", "rfstudy.trackers.kalman"} <= set(keys.run_modules("sixth"))


def test_an_edit_recomputes_exactly_the_runs_that_compute_with_it(tmp_path):
    root = tmp_path / "src"
    root.mkdir()
    shutil.copytree(REPO / "rfstudy", root / "rfstudy", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(REPO / "params", root / "params")
    base = keys_of(root)
    assert len(set(base.values())) == len(METHODS)

    for module in ("rfstudy.plots.evaluation", "rfstudy.cli", "rfstudy.study.store", "rfstudy.study.sweep", "rfstudy.study.notebooks"):
        edit(root, module)
    assert keys_of(root) == base                                  # plots, CLI, store, analyses: all reused

    edit(root, "rfstudy.trackers.kalman")                      # one tracker: its runs and its importers'
    after = keys_of(root)
    changed = {m for m in METHODS if after[m] != base[m]}
    assert changed == {m for m in METHODS if "rfstudy.trackers.kalman" in keys.run_modules(m)}
    assert "kf" in changed and "ddpm" not in changed and "esprit" not in changed
    assert "ddpm_plus" in changed                                  # its rows are the cv filter's tracks

    for module in ("rfstudy.trackers.plus.tracker", "rfstudy.study.pretraining"):   # ddpm_plus, its pre-training
        edit(root, module)
        again = keys_of(root)
        assert {m for m in METHODS if again[m] != after[m]} == {"ddpm_plus"}, module
        after = again

    edit(root, "rfstudy.sim.scene")                                # the simulator: every run
    final = keys_of(root)
    assert all(final[m] != after[m] for m in METHODS)
