"""The library's layers: no import runs back up, and importing the package changes nothing."""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / "rfstudy"

# One layer per package: a module may import its own package and the packages below it, never
# one above (and the import graph has no circle, inside a package either). The five top-level
# modules rfstudy.array/echo/doa/bounds/params are the stable paths for code outside the
# repository, aliases of the modules in their packages: the top layer, so no module inside the
# library may import them.
LAYERS: dict[str, int] = {
    "rfstudy": 0, "rfstudy.core": 0,
    "rfstudy.sim": 1,
    "rfstudy.estimators": 2,
    "rfstudy.models": 3,
    "rfstudy.trackers": 4,
    "rfstudy.study": 5,
    "rfstudy.plots": 6,
    "rfstudy.bench": 7,
    "rfstudy.cli": 8, "rfstudy.__main__": 8,
    "rfstudy.array": 9, "rfstudy.echo": 9, "rfstudy.doa": 9, "rfstudy.bounds": 9, "rfstudy.params": 9,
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


def _is_module(name: str) -> bool:
    base = PKG.parent.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def _imports(path: Path):
    """Every rfstudy module imported anywhere in the file (module level or inside functions):
    ``from rfstudy.sim import scene`` imports ``rfstudy.sim`` and ``rfstudy.sim.scene``."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "rfstudy":
            yield node.module
            yield from (f"{node.module}.{a.name}" for a in node.names if _is_module(f"{node.module}.{a.name}"))
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names if a.name.split(".")[0] == "rfstudy")


def upward_imports(name: str, path: Path) -> list[str]:
    """The imports of module ``name`` (source ``path``) that run up a layer."""
    mine = layer(name)
    return [m for m in _imports(path) if layer(m) > mine]


@pytest.mark.parametrize("name,path", list(_modules()), ids=[n for n, _ in _modules()])
def test_no_import_runs_back_up_the_layers(name, path):
    upward = upward_imports(name, path)
    assert not upward, f"{name} (layer {layer(name)}) imports {upward} from a layer above"


def test_every_package_is_a_layer():
    """A new package (or a new top-level module) must be given its layer here."""
    for name, _ in _modules():
        layer(name)
    tops = {p.stem for p in PKG.glob("*.py")} | {p.parent.name for p in PKG.glob("*/__init__.py")}
    assert tops - {"__init__"} <= {n.split(".")[1] for n in LAYERS if n != "rfstudy"}


def test_the_rule_catches_an_upward_import_and_a_facade(tmp_path):
    """The check itself: the simulator importing the study, or any library module importing a
    stable top-level path, is reported."""
    src = tmp_path / "x.py"
    src.write_text("def f():\n    from rfstudy.study import store\n    import rfstudy.doa\n")
    assert upward_imports("rfstudy.sim.x", src) == ["rfstudy.study", "rfstudy.study.store", "rfstudy.doa"]
    src.write_text("from rfstudy.sim import scene\nfrom rfstudy.core.types import Prediction\n")
    assert upward_imports("rfstudy.estimators.x", src) == []


def test_the_stable_paths_are_the_layer_modules():
    import rfstudy.array, rfstudy.bounds, rfstudy.doa, rfstudy.echo, rfstudy.params  # noqa: E401
    from rfstudy.core import params
    from rfstudy.estimators import bounds, doa
    from rfstudy.sim import array, echo

    assert (rfstudy.array, rfstudy.echo, rfstudy.doa, rfstudy.bounds, rfstudy.params) == (array, echo, doa, bounds, params)
    from rfstudy.doa import esprit, music  # noqa: F401
    from rfstudy.params import ParamsError, load  # noqa: F401
    from rfstudy.bounds import full_crb, receive_only_crb  # noqa: F401


def test_import_has_no_side_effects():
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "RFSTUDY_BLAS_THREADS")}
    code = ("import os, rfstudy, rfstudy.core.params, rfstudy.sim.scene, rfstudy.study.runner; "
            "print(os.environ.get('OPENBLAS_NUM_THREADS'))")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         cwd=PKG.parent)
    assert out.stdout.strip() == "None"
    code = "import os, rfstudy.core.runtime; rfstudy.core.runtime.limit_threads(); print(os.environ['OPENBLAS_NUM_THREADS'])"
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
