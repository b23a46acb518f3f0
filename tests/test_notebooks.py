"""Notebook tests: every notebook of the ordered list runs headless with papermill on the ci profile.

The notebooks share one results folder, as `python -m rfstudy regenerate` does, so later
notebooks may reuse the closed-loop runs of earlier ones. A notebook that raises fails the suite;
every figure it must save exists as PNG and PDF.
"""
from __future__ import annotations

import json

import papermill as pm
import pytest

from rfstudy.study.notebooks import NOTEBOOKS


@pytest.mark.notebooks
@pytest.mark.parametrize("nb", NOTEBOOKS, ids=[nb.name for nb in NOTEBOOKS])
def test_notebook_runs_on_ci(nb, session_results):
    assert nb.path.exists(), f"{nb.path} is in rfstudy.study.notebooks.NOTEBOOKS but missing"
    out_nb = session_results / "notebooks" / f"{nb.name}.ipynb"
    out_nb.parent.mkdir(parents=True, exist_ok=True)
    pm.execute_notebook(str(nb.path), str(out_nb), kernel_name="python3", cwd=str(nb.path.parent),
                        progress_bar=False,
                        parameters={"profile": "ci", "out_dir": str(session_results)})
    for stem in nb.figures:
        for ext in ("png", "pdf"):
            fig = session_results / "figures" / f"{stem}.{ext}"
            assert fig.is_file() and fig.stat().st_size > 0, f"{nb.name} did not save {fig.name}"


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=[nb.name for nb in NOTEBOOKS])
def test_notebook_committed_clean(nb):
    """Committed without outputs; the first code cell is the papermill parameters cell of literals."""
    data = json.loads(nb.path.read_text())
    code = [c for c in data["cells"] if c["cell_type"] == "code"]
    assert all(not c.get("outputs") and c.get("execution_count") is None for c in code), \
        f"{nb.name} carries outputs"
    first = code[0]
    assert "parameters" in first.get("metadata", {}).get("tags", []), f"{nb.name}: no parameters cell"
    src = "".join(first["source"])
    import ast

    declared = {node.target.id for node in ast.parse(src).body if isinstance(node, ast.AnnAssign)}
    for name in ("profile", "params_file", "overrides", "out_dir"):
        assert name in declared, f"{nb.name}: parameters cell lacks {name}"
    for node in ast.parse(src).body:   # literals only: papermill does not recompute derived values
        assert isinstance(node, ast.AnnAssign) and node.simple and node.value is not None, \
            f"{nb.name}: every parameter must be an annotated assignment (name: type = literal)"
        assert isinstance(node.value, (ast.Constant, ast.List, ast.Dict, ast.Tuple, ast.UnaryOp)), \
            f"{nb.name}: parameters cell must hold literal assignments only"
        value = ast.literal_eval(node.value)
        kind = ast.unparse(node.annotation)    # the annotation names the literal's type
        base = {"str": str, "int": int, "float": (int, float), "bool": bool}.get(kind.split("[")[0])
        if kind.startswith("list"):
            assert isinstance(value, list), f"{nb.name}: {node.target.id} is annotated {kind}"
        elif base is not None:
            assert isinstance(value, base), f"{nb.name}: {node.target.id} is annotated {kind}"
