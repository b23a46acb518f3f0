"""Parameter files on disk: where the profiles are (:data:`PARAMS_DIR`), reading one (YAML 1.2
numbers, a size limit, refusals with the dotted key: :func:`_read_yaml`) and the schema, the
paper's profile (:func:`_schema`), which every other module of the parameters reads from here.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Iterator

import yaml

from rfstudy.core.checks import ParamsError, short

_CHECKOUT = Path(__file__).resolve().parents[2]
#: the profiles: the checkout's ``params/`` (a clone, an editable install), else the copy that a
#: plain ``pip install .`` puts into the package (``rfstudy/profiles/``, setup.py)
PARAMS_DIR = (_CHECKOUT / "params" if (_CHECKOUT / "params" / "paper.yaml").is_file()
              else Path(__file__).resolve().parents[1] / "profiles")
SCHEMA_PROFILE = "paper"


MAX_FILE_BYTES = 1 << 20        # a parameter file is a page of text: larger files are refused unread
MAX_YAML_NODES = 10_000         # nodes of a document with every alias expanded (paper.yaml: ~200)


class _KeyedYAMLError(yaml.YAMLError):
    """A YAML document that parses but is refused, with the dotted key where it happens."""

    def __init__(self, path: list[str], message: str):
        super().__init__(message)
        self.path, self.message = path, message


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads YAML 1.2 floats such as ``1e-3`` and ``28e9`` as numbers, and
    refuses, before anything is constructed:

    - a document of more than :data:`MAX_YAML_NODES` values as written (a list of 10^5 seeds: the
      message names the longest list or mapping and its length),
    - a document whose aliases expand to more than :data:`MAX_YAML_NODES` nodes (an "alias bomb":
      a few hundred bytes that expand to gigabytes once printed or hashed),
    - a mapping that has a key twice (a section or a leaf written twice: YAML would let the last
      one silently win); ``<<`` merge keys are YAML's own and may repeat."""

    def compose_document(self):
        node = super().compose_document()
        nodes = list(_distinct_nodes(node))
        if len(nodes) > MAX_YAML_NODES:
            path, big = max(((p, n) for p, n in nodes if isinstance(n, (yaml.SequenceNode, yaml.MappingNode))),
                            key=lambda pn: len(pn[1].value), default=([], node))
            what = "list" if isinstance(big, yaml.SequenceNode) else "mapping"
            raise _KeyedYAMLError(path, f"a {what} of {len(big.value)} entries (a parameter file holds at most "
                                        f"{MAX_YAML_NODES} values)")
        size = _expanded_size(node)
        if size > MAX_YAML_NODES:
            raise yaml.YAMLError(f"the document expands to {'more than ' if size == math.inf else ''}"
                                 f"{size if size != math.inf else MAX_YAML_NODES} nodes with its aliases "
                                 f"(limit {MAX_YAML_NODES}); aliases may not nest that deep")
        for path, n in nodes:
            if not isinstance(n, yaml.MappingNode):
                continue
            first: dict = {}
            for key_node, _ in n.value:
                if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                seen = first.setdefault((key_node.tag, key_node.value), key_node)
                if seen is not key_node:
                    a, b = seen.start_mark, key_node.start_mark
                    where = (f"lines {a.line + 1} and {b.line + 1}" if a.line != b.line
                             else f"line {a.line + 1}, columns {a.column + 1} and {b.column + 1}")
                    raise _KeyedYAMLError(path + [str(key_node.value)], f"written twice ({where}); keep one "
                                                                        "(YAML would silently use the last)")
        return node


def _distinct_nodes(root) -> Iterator[tuple[list[str], Any]]:
    """``(dotted path as a list, node)`` of every distinct node of a composed YAML graph, each once
    (an alias is not followed twice), depth first; the path names mapping keys and list indices."""
    seen: set[int] = set()
    stack: list[tuple[list[str], Any]] = [([], root)]
    while stack:
        path, node = stack.pop()
        if id(node) in seen:
            continue
        seen.add(id(node))
        yield path, node
        if isinstance(node, yaml.MappingNode):
            for k, v in reversed(node.value):
                name = str(k.value) if isinstance(k, yaml.ScalarNode) else "?"
                stack.append((path + [name], v))
                stack.append((path, k))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((path + [f"[{i}]"], v) for i, v in reversed(list(enumerate(node.value))))


def _expanded_size(root) -> float:
    """Node count of a composed YAML graph with every alias expanded, without expanding it (each
    node's count is computed once); ``inf`` for a recursive anchor or beyond the limit."""
    sizes: dict[int, float] = {}
    stack = [(root, False)]
    while stack:
        node, done = stack.pop()
        if id(node) in sizes and not done:
            if sizes[id(node)] < 0:          # still being counted: the node contains itself
                return math.inf
            continue
        children = ([c for pair in node.value for c in pair] if isinstance(node, yaml.MappingNode)
                    else list(node.value) if isinstance(node, yaml.SequenceNode) else [])
        if not done:
            sizes[id(node)] = -1
            stack.append((node, True))
            stack.extend((c, False) for c in children if id(c) not in sizes or sizes[id(c)] < 0)
            continue
        total = 1 + sum(sizes[id(c)] for c in children)
        sizes[id(node)] = total if total <= MAX_YAML_NODES else math.inf
    return sizes[id(root)]


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                  |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                  |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                  |[-+]?\.(?:inf|Inf|INF)
                  |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def _resolve(source: str | Path) -> Path:
    s = str(source)
    if s.endswith((".yaml", ".yml")) or "/" in s:
        return Path(s)
    return PARAMS_DIR / f"{s}.yaml"


def _read_yaml(path: Path) -> dict:
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in PARAMS_DIR.glob("*.yaml")))
        raise ParamsError(path, None, f"no such parameter file (profiles in params/: {known})")
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ParamsError(path, None, f"{size} bytes: not a parameter file (limit {MAX_FILE_BYTES})")
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParamsError(path, None, f"not a UTF-8 text file (byte 0x{exc.object[exc.start]:02x} at "
                                      f"offset {exc.start})") from None
    except OSError as exc:
        raise ParamsError(path, None, f"cannot read the file ({exc.strerror or exc})") from None
    data = _yaml(text, path)
    if data is None:
        raise ParamsError(path, None, "empty parameter file (start it with 'inherit: paper', or a profile "
                                      "name, to change only some parameters)")
    if not isinstance(data, dict):
        raise ParamsError(path, None, f"a parameter file must be a YAML mapping, got {short(data)}")
    if not data:
        raise ParamsError(path, None, "no parameters in the file (start it with 'inherit: paper')")
    return data


def _yaml(text: str, source: str | Path, key: str | None = None) -> Any:
    """``text`` parsed with :class:`_Loader`; a :class:`ParamsError` with the position otherwise."""
    try:
        return yaml.load(text, Loader=_Loader)
    except _KeyedYAMLError as exc:
        dotted = ".".join(filter(None, [key or ""] + [p for p in exc.path if not p.startswith("[")]))
        raise ParamsError(source, dotted or None, exc.message) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ParamsError(source, key, f"invalid YAML{at}: {str(problem)[:200]}") from None
    except RecursionError:
        raise ParamsError(source, key, "invalid YAML: nested too deeply") from None


_SCHEMA_CACHE: dict | None = None


def _schema() -> dict:
    global _SCHEMA_CACHE
    if _SCHEMA_CACHE is None:
        _SCHEMA_CACHE = _read_yaml(PARAMS_DIR / f"{SCHEMA_PROFILE}.yaml")
    return _SCHEMA_CACHE
