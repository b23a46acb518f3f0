"""Typed settings: each section of the parameter tree is a small frozen dataclass that validates
itself when it is built.

The classes are generated from the schema, ``params/paper.yaml`` (every key's name, type, paper
default and its comment live there, in one home): section ``cv`` is :class:`CvSettings`,
``scene.types.car`` is :class:`SceneTypesCarSettings`, each field annotated with the type of its
paper default. A section is read as attributes (``params.cv.gate_prob``) or as a read-only mapping
(``params.cv["gate_prob"]``, ``.get``, ``.to_dict()``), and built either by
:class:`rfstudy.core.params.Params` from a profile or directly, with the paper's defaults for the
keys not given::

    from rfstudy.core.settings import CvSettings
    CvSettings(gate_prob=0.99)             # the paper's cv section but for the gate
    CvSettings(gate_prob=2.0)              # ParamsError: <CvSettings>: cv.gate_prob: must be in (0, 1] ...

Why dataclasses and not pydantic: the checks are the study's own (ranges, relations between
sections, the allowed values read from the module that uses them, :mod:`rfstudy.core.validation`)
and the loader already checks every key and type with a message naming the file and the key, so a
validation framework would add a dependency and a second dialect of messages for what a frozen
dataclass and one ``__post_init__`` do.

A section's relations to other sections (``scene.q_values`` against ``system.n_rx``) are checked
against the tree it was built from, or, built directly, against the paper's tree with this section
replaced.
"""
from __future__ import annotations

import contextvars
import copy
import dataclasses
from collections.abc import Mapping
from typing import Any, Iterator

from rfstudy.core.checks import ParamsError, short
from rfstudy.core.validation import section_problems
from rfstudy.core.yamlfile import _schema

#: (full tree, source) of the profile being built, for the checks that read other sections
_BUILDING: contextvars.ContextVar[tuple[dict, str] | None] = contextvars.ContextVar("settings_tree", default=None)


def type_ok(default: Any, value: Any) -> bool:
    """Whether ``value`` has the type of the schema's ``default`` (an int is a float's number;
    true/false is neither)."""
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, (int, float))
    if isinstance(default, int):
        return isinstance(value, int)
    if isinstance(default, list):
        if not isinstance(value, list):
            return False
        if default:
            return all(type_ok(default[0], v) for v in value)
        return True
    return isinstance(value, type(default))


def type_name(default: Any) -> str:
    """How an error message names the type of ``default``."""
    if isinstance(default, list):
        return f"a list of {type_name(default[0]) if default else 'values'}"
    return {bool: "true/false", int: "an integer", float: "a number", str: "a string"}.get(
        type(default), type(default).__name__)


def _annotation(default: Any) -> str:
    if isinstance(default, list):
        return f"list[{_annotation(default[0])}]" if default else "list"
    return type(default).__name__


class Settings(Mapping):
    """Base of the typed sections: frozen dataclass fields, read as attributes or as a mapping."""

    _path: str = ""            # the section's dotted path in the tree ("cv", "scene.types.car")

    # the mapping protocol, over the fields
    def __getitem__(self, key: str) -> Any:
        if key in self.__dataclass_fields__:
            return getattr(self, key)
        raise KeyError(key)

    def __iter__(self) -> Iterator[str]:
        return iter(self.__dataclass_fields__)

    def __len__(self) -> int:
        return len(self.__dataclass_fields__)

    def __getattr__(self, key: str) -> Any:        # only reached for a name that is not a field
        if key.startswith("__"):
            raise AttributeError(key)
        raise AttributeError(f"no parameter '{self._path}.{key}' (from {self.__dict__.get('_source', '<settings>')})")

    def to_dict(self) -> dict:
        return {k: v.to_dict() if isinstance(v, Settings) else copy.deepcopy(v) for k, v in self.items()}

    def __post_init__(self):
        source = self.__dict__.get("_source") or (_BUILDING.get() or (None, f"<{type(self).__name__}>"))[1]
        object.__setattr__(self, "_source", source)
        schema = _schema_at(self._path)
        for key, default in schema.items():          # the types, for a section built directly
            value = getattr(self, key)
            dotted = f"{self._path}.{key}"
            if isinstance(default, dict):
                if isinstance(value, Mapping) and not isinstance(value, Settings):
                    object.__setattr__(self, key, settings_class(dotted)(**value))
                elif not isinstance(value, Settings):
                    raise ParamsError(source, dotted, "must be a mapping of parameters")
            elif not type_ok(default, value):
                raise ParamsError(source, dotted, f"must be {type_name(default)}, got {short(value)}")
            elif isinstance(default, float) and not isinstance(value, float):
                object.__setattr__(self, key, float(value))
        if "." in self._path:                        # a nested mapping: its section checks it
            return
        building = _BUILDING.get()
        if building is None:                         # built directly: the paper's tree around it
            tree = copy.deepcopy(_schema())
            tree[self._path] = self.to_dict()
            tree.setdefault("profile", "paper")
        else:
            tree = building[0]
        for key, ok, message in section_problems(self._path, tree):
            if not ok:
                raise ParamsError(source, key, message)


def _schema_at(path: str) -> dict:
    node = _schema()
    for part in path.split("."):
        node = node[part]
    return node


def _class_name(path: str) -> str:
    return "".join(part.capitalize() for part in path.replace(".", "_").split("_")) + "Settings"


_CLASSES: dict[str, type] = {}


def settings_class(path: str) -> type:
    """The typed dataclass of the section at dotted ``path`` of the schema (built once)."""
    if path not in _CLASSES:
        schema = _schema_at(path)
        specs = []
        for key, default in schema.items():
            if isinstance(default, dict):
                nested = settings_class(f"{path}.{key}")
                specs.append((key, nested.__name__, dataclasses.field(default_factory=nested)))
            elif isinstance(default, list):
                specs.append((key, _annotation(default), dataclasses.field(default_factory=lambda d=default: list(d))))
            else:
                specs.append((key, _annotation(default), dataclasses.field(default=default)))
        cls = dataclasses.make_dataclass(_class_name(path), specs, bases=(Settings,), frozen=True, eq=True,
                                         namespace={"_path": path, "__module__": __name__,
                                                    "__doc__": f"Section ``{path}`` of the parameter tree "
                                                               f"(keys, types, defaults: params/paper.yaml)."})
        _CLASSES[path] = cls
        globals()[cls.__name__] = cls                 # importable and picklable by name
    return _CLASSES[path]


def section(name: str, tree: dict, source: str) -> Settings:
    """Section ``name`` of the full tree ``tree`` (from ``source``), typed and validated: raises
    :class:`~rfstudy.core.checks.ParamsError` naming ``source`` and the key of the first failed check."""
    token = _BUILDING.set((tree, str(source)))
    try:
        return settings_class(name)(**tree[name])
    finally:
        _BUILDING.reset(token)


def validate(data: dict, source) -> dict[str, Settings]:
    """Raise :class:`~rfstudy.core.checks.ParamsError` naming ``source`` and the key of the first
    check the full tree ``data`` fails: the keys outside the sections, then each section as its
    typed object checks itself (ranges, allowed values, relations), then the memory estimate
    (:mod:`rfstudy.core.budget`). Returns the typed sections by name."""
    from rfstudy.core import budget  # late import: the memory estimate reads the validated sizes

    for key, ok, message in section_problems("", data):
        if not ok:
            raise ParamsError(source, key, message)
    typed = {name: section(name, data, str(source)) for name in data if isinstance(data[name], dict)}
    too_big = budget.memory_refusal(data)
    if too_big:
        raise ParamsError(source, *too_big)
    return typed


def section_names() -> list[str]:
    """The sections of the schema, in its order."""
    return [k for k, v in _schema().items() if isinstance(v, dict)]


def __getattr__(name: str):                           # PEP 562: CvSettings & co. on first use
    if name.endswith("Settings") and name != "Settings":
        for path in section_names():
            _all_classes(path)
        if name in globals():
            return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _all_classes(path: str) -> None:
    settings_class(path)
    for key, default in _schema_at(path).items():
        if isinstance(default, dict):
            _all_classes(f"{path}.{key}")
