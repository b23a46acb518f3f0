"""The library's layers: no import runs back up, and importing the package changes nothing."""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "rfstudy"

# core -> simulator -> estimators -> trackers -> closed loop -> store -> executor -> study -> analyses
LAYERS: dict[str, int] = {
    "rfstudy": 0, "rfstudy.types": 0, "rfstudy.seeds": 0, "rfstudy.params": 0, "rfstudy.runtime": 0,
    "rfstudy.envvars": 0, "rfstudy.budget": 0, "rfstudy.safeio": 0, "rfstudy.checks": 0,
    "rfstudy.array": 1, "rfstudy.echo": 1, "rfstudy.scene": 1, "rfstudy.linkbudget": 1,
    "rfstudy.doa": 2, "rfstudy.beams": 2, "rfstudy.features": 2, "rfstudy.metrics": 2, "rfstudy.models": 2,
    "rfstudy.bounds": 2,
    "rfstudy.trackers": 3,
    "rfstudy.loop": 4, "rfstudy.closed_loop": 4, "rfstudy.progress": 4,
    "rfstudy.store": 5,
    "rfstudy.executor": 6,
    "rfstudy.runner": 7,
    "rfstudy.studies": 8, "rfstudy.diagnostics": 8, "rfstudy.sweep": 8, "rfstudy.plots": 8, "rfstudy.notebooks": 8,
    "rfstudy.cli": 9, "rfstudy.__main__": 9, "rfstudy.bench": 9,
}


def layer(module: str) -> int:
    """The layer of ``module``: that of its longest listed prefix (a package gives its modules')."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        name = ".".join(parts[:n])
        if name in LAYERS:
            return LAYERS[name]
    raise KeyError(f"{module} has no layer in tests/test_layers.py LAYERS")


def _modules():
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        name = ".".join(rel.parts).removesuffix(".__init__")
        yield name, path


def _imports(path: Path):
    """Every rfstudy module imported anywhere in the file (module level or inside functions)."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "rfstudy":
            if node.module == "rfstudy":
                yield from (f"rfstudy.{a.name}" for a in node.names)
            else:
                yield node.module
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names if a.name.split(".")[0] == "rfstudy")


@pytest.mark.parametrize("name,path", list(_modules()), ids=[n for n, _ in _modules()])
def test_no_import_runs_back_up_the_layers(name, path):
    mine = layer(name)
    upward = [m for m in _imports(path) if layer(m) > mine]
    assert not upward, f"{name} (layer {mine}) imports {upward} from a layer above"


def test_import_has_no_side_effects():
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "RFSTUDY_BLAS_THREADS")}
    code = ("import os, rfstudy, rfstudy.params, rfstudy.scene, rfstudy.runner; "
            "print(os.environ.get('OPENBLAS_NUM_THREADS'))")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         cwd=PKG.parent)
    assert out.stdout.strip() == "None"
    code = "import os, rfstudy.runtime; rfstudy.runtime.limit_threads(); print(os.environ['OPENBLAS_NUM_THREADS'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         cwd=PKG.parent)
    assert out.stdout.strip() == "1"


def test_the_import_graph_has_no_circle():
    """Every import, lazy ones included: a circle (even inside one layer) fails."""
    graph = {name: {m for m in _imports(path) if m != name} for name, path in _modules()}
    known = set(graph)
    graph = {n: {m if m in known else m.rsplit(".", 1)[0] for m in deps} & known for n, deps in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                raise AssertionError("import circle: " + " -> ".join(stack[stack.index(m):] + [m]))
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)
