"""Numbers the notebooks record with rfstudy.notebooks.record_summary, asserted on the ci profile.

Each notebook is executed (ci profile) into the session's shared results folder unless an earlier
test of the session has already done so.
"""
from __future__ import annotations

import math

import papermill as pm
import pytest

import rfstudy.params
from rfstudy import sweep
from rfstudy.notebooks import NOTEBOOKS, read_summary


def _summary(session_results, name: str) -> dict:
    path = session_results / "tables" / f"{name}.summary.json"
    if not path.is_file():
        nb = {n.name: n for n in NOTEBOOKS}[name]
        out_nb = session_results / "notebooks" / f"{name}.ipynb"
        out_nb.parent.mkdir(parents=True, exist_ok=True)
        pm.execute_notebook(str(nb.path), str(out_nb), kernel_name="python3", cwd=str(nb.path.parent),
                            progress_bar=False, parameters={"profile": "ci", "out_dir": str(session_results)})
    return read_summary(session_results, name)


@pytest.mark.notebooks
def test_06_sensing_regimes_numbers(session_results):
    P = rfstudy.params.load("ci")
    s = _summary(session_results, "06_sensing_regimes")
    regs = sweep.regimes(P)
    assert s["n_regimes"] == len(regs)
    # the bounds' ordering holds on every inference block of every regime
    assert s["full_le_rx_share"] == 1.0 and s["clutter_ge_noise_share"] == 1.0
    grid = set(P.sweep.offsets_db) | set(P.sweep.coarse_offsets_db)
    firsts = {k: v for k, v in s.items() if k.startswith("first_below_ref_db.")}
    assert len(firsts) == len(sweep.methods(P)) * len(P.sweep.clutter_dbm)
    assert all(v is None or v in grid for v in firsts.values())
    # strong targets, no clutter: the subspace methods read the echo (below both references) and
    # improve on the paper's link budget, yet stay above the full CRB of the lit targets
    hi, lo = max(P.sweep.offsets_db), min(P.sweep.offsets_db)
    ref = min(s["ref_train_mean_deg"], s["ref_grid_deg"])
    for m in ("music", "esprit"):
        assert s[f"rsse_angle_assign.{m}.none.{hi:g}"] < ref
        assert s[f"rsse_angle_assign.{m}.none.{hi:g}"] < s[f"rsse_angle_assign.{m}.none.{lo:g}"]
        assert s[f"first_below_ref_db.{m}.none"] is not None and s[f"first_below_ref_db.{m}.none"] <= hi
        gap = s.get(f"crb_gap_db.{m}.none")
        if hi == 100.0:
            assert gap is not None and math.isfinite(gap) and gap > 0
