"""Run keys: what a closed-loop run's cached result is filed under, so that a run is reused
exactly when nothing it computes with has changed.

``run_key(params, method, Q, seed)`` hashes (:func:`key_parameters`):

* the effective parameters, minus presentation-only keys (:data:`PRESENTATION_KEYS`: which runs
  exist, the profile's name, where and how runs are stored and executed) and minus the sections
  only other methods read (:func:`section_readers`, from each tracker's ``sections``);
* the method, Q and the seed;
* the fingerprint of the code the run computes with (:func:`run_code_version`): the sources of
  :func:`run_modules`, the import closure of the closed loop, of the method's tracker module and
  of its study-layer preparation (``closed_loop.PREPARE``). So an edit of a plot, the CLI, a
  notebook helper, the store or another method's tracker reuses the run; an edit of the
  simulator, the estimators, the loop or the method's own tracker recomputes it;
* the pinned arithmetic (:func:`rfstudy.core.runtime.arithmetic`).
"""
from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path

import rfstudy
from rfstudy.core import runtime

# Keys that never change a run's numbers: which runs exist (seeds, Q values, methods), the
# profile's name, how the store works (checkpoint cadence and retention) and where runs execute
# (rfstudy.study.executor: a run computes the same numbers in any worker). scene.n_targets is
# replaced by the run's own Q.
PRESENTATION_KEYS: tuple[str, ...] = (
    "profile", "seeds", "scene.q_values", "scene.n_targets",
    "run.methods", "run.extra_methods", "run.beyond_methods", "run.checkpoint_every", "run.keep_checkpoints",
    "run.executor", "run.scheduler", "run.workers",
    "sweep",      # the sensing-regime grid of notebook 06: which runs exist, not what they compute
)


@lru_cache(maxsize=1)
def section_readers() -> dict[str, frozenset[str]]:
    """Sections (or dotted keys) read by some methods only, and which methods read them: derived
    from each registered tracker's ``sections`` (:class:`rfstudy.trackers.base.Tracker`).

    A change in such a section re-keys only the runs of its readers. A section no tracker declares
    is read by every method. A dotted key ``section.key`` overrides the section's readers for that
    key. A method whose module cannot be imported declares nothing (so its own sections are keyed
    by every method: conservative).
    """
    from rfstudy.trackers import METHODS, tracker_class

    readers: dict[str, set[str]] = {}
    for method in METHODS:
        try:
            declared = tracker_class(method).sections
        except ImportError:
            continue
        for section in declared:
            readers.setdefault(section, set()).add(method)
    return {k: frozenset(v) for k, v in sorted(readers.items())}


def known_methods() -> frozenset[str]:
    """The registered method names (rfstudy.trackers.METHODS); other names key on every section."""
    from rfstudy.trackers import METHODS

    return frozenset(METHODS)


_PKG = Path(rfstudy.__file__).resolve().parent
LOOP_MODULE = "rfstudy.study.closed_loop"   # what every run computes with, besides its tracker


@lru_cache(maxsize=1)
def code_version() -> str:
    """``<rfstudy.__version__>+<hash>`` of every ``*.py`` source of the library: the whole code, for
    tables' metadata. A run's key holds :func:`run_code_version` instead."""
    return _fingerprint(sorted(".".join(p.relative_to(_PKG.parent).with_suffix("").parts).removesuffix(".__init__")
                               for p in _PKG.rglob("*.py")))


def _module_path(name: str) -> Path | None:
    """The source file of library module ``name`` (a package's ``__init__.py``), or None."""
    base = _PKG.parent.joinpath(*name.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


@lru_cache(maxsize=None)
def module_imports(name: str) -> frozenset[str]:
    """The library modules that module ``name`` imports anywhere in its source (module level or
    inside a function), with the packages whose ``__init__`` such an import runs."""
    import ast

    path = _module_path(name)
    if path is None:
        return frozenset()
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        targets: list[str] = []
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "rfstudy":
            targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names if a.name.split(".")[0] == "rfstudy"]
        for t in targets:
            parts = t.split(".")
            found.update(".".join(parts[:n]) for n in range(1, len(parts) + 1)
                         if _module_path(".".join(parts[:n])) is not None)
    found.discard(name)
    return frozenset(found)


def module_closure(roots) -> list[str]:
    """``roots`` and every library module they import, directly or not (sorted)."""
    seen, todo = set(), list(roots)
    while todo:
        m = todo.pop()
        if m not in seen and _module_path(m) is not None:
            seen.add(m)
            todo.extend(module_imports(m))
    return sorted(seen)


def run_modules(method: str) -> list[str]:
    """The library modules a run of ``method`` computes with: the closed loop's imports (the
    simulator, the beams, the metrics, the loop), the method's tracker module's and those of its
    preparation in the study layer (``closed_loop.PREPARE``: the pre-training of ddpm_plus and
    cnn_plus). A method that is not registered takes every tracker module (conservative)."""
    from rfstudy.study.closed_loop import PREPARE
    from rfstudy.trackers import METHODS

    trackers = [METHODS[method].split(":")[0]] if method in METHODS else [v.split(":")[0] for v in METHODS.values()]
    prepare = [PREPARE[method].split(":")[0]] if method in PREPARE else sorted({v.split(":")[0] for v in PREPARE.values()}) \
        if method not in METHODS else []
    return module_closure([LOOP_MODULE, *trackers, *prepare])


@lru_cache(maxsize=None)
def run_code_version(method: str) -> str:
    """``<rfstudy.__version__>+<hash>`` of the sources of :func:`run_modules` only: editing a plot,
    the CLI, a notebook helper, the store or another method's tracker leaves this run's key (and
    so its cached result) as it is; editing the simulator or the loop changes every run's."""
    return _fingerprint(run_modules(method))


def _fingerprint(modules) -> str:
    h = hashlib.sha256()
    for name in modules:
        path = _module_path(name)
        h.update(path.relative_to(_PKG).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return f"{rfstudy.__version__}+{h.hexdigest()[:12]}"


def _drop(tree: dict, dotted: str) -> None:
    *parents, leaf = dotted.split(".")
    node = tree
    for part in parents:
        node = node.get(part)
        if not isinstance(node, dict):
            return
    node.pop(leaf, None)


def key_parameters(params, method: str, n_targets: int, seed: int) -> dict:
    """The effective parameters that can change the run (method, Q, seed), hashed by :func:`run_key`."""
    tree = params.to_dict()
    for dotted in PRESENTATION_KEYS:
        _drop(tree, dotted)
    if method in known_methods():
        section_map = section_readers()
        for section, readers in section_map.items():
            if "." in section or method in readers:
                continue
            kept = {k: tree.get(section, {}).get(k.split(".", 1)[1]) for k, r in section_map.items()
                    if k.startswith(section + ".") and method in r}
            tree.pop(section, None)
            for dotted, value in kept.items():
                if value is not None:
                    tree.setdefault(section, {})[dotted.split(".", 1)[1]] = value
    return {"params": tree, "method": str(method), "n_targets": int(n_targets), "seed": int(seed),
            "code": run_code_version(str(method)), "arithmetic": runtime.arithmetic()}


def run_key(params, method: str, n_targets: int, seed: int) -> str:
    """16-hex-digit hash of :func:`key_parameters`."""
    blob = json.dumps(key_parameters(params, method, n_targets, seed), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def run_dir(root, params, method: str, n_targets: int, seed: int) -> Path:
    """``root/runs/<method>-Q<q>-s<seed>-<key>/`` (not created)."""
    key = run_key(params, method, n_targets, seed)
    return Path(root) / "runs" / f"{method}-Q{int(n_targets)}-s{int(seed)}-{key}"


