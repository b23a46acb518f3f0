"""Numbers the notebooks record (rfstudy.notebooks.record_summary), asserted on the ci profile.

These read what the notebook tests (tests/test_notebooks.py) wrote into the shared session
results folder; conftest runs this file last.
"""
from __future__ import annotations

import math

import pytest

from rfstudy.notebooks import read_summary


def _summary(session_results, name):
    path = session_results / "tables" / f"{name}.summary.json"
    if not path.exists():
        pytest.skip(f"notebook {name} did not run in this session")
    return read_summary(session_results, name)


@pytest.mark.notebooks
def test_07_beyond_the_paper_numbers(session_results):
    s = _summary(session_results, "07_beyond_the_paper")
    assert s["a_n_seeds"] == 2.0                                   # ci: seed 0 plus extra_seeds = 1
    assert all(v is not None and math.isfinite(v) for v in s.values())
    assert s["a_claim_all"] in (0.0, 1.0)
    # without clutter at +100 dB the echo carries the targets: ESPRIT beats the uniform grid that
    # never looks at the echo (ci's ddpm_plus, 2 pre-training epochs on 48 blocks, is not asked to)
    assert s["a_esprit_rsse_angle_deg_assign"] < s["a_grid_rsse_angle_deg_assign"]
    for r in "abc":                                                # angles inside the sector
        assert 0.0 < s[f"{r}_ddpm_plus_rsse_angle_deg_assign"] < 120.0 * 3 ** 0.5
    for r in "abc":                                                # GOSPA is capped by the cut-off
        for m in ("ddpm_plus", "cnn_plus", "esprit"):
            assert 0.0 <= s[f"{r}_{m}_gospa"] <= 10.0 * 3 ** 0.5 * 1.01   # sqrt(Q c^2) at Q = 3, c = 10
