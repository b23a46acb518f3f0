"""Parameter profiles: loading, inheritance and overrides, into :class:`Params`, whose sections are
typed settings objects (:mod:`rfstudy.core.settings`) that validate themselves with the rules of
:mod:`rfstudy.core.validation`, the one place every check and range lives; the files themselves
are read by :mod:`rfstudy.core.yamlfile`.

``params/paper.yaml`` is both the source of every default and the schema: a profile may only
set keys that exist there, with values of the same type. Other profiles name their parent with
``inherit: paper`` and override only what they change.

>>> p = load("ci", **{"system.n_blocks": 30})
>>> p.system.n_blocks
30
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
from pathlib import Path
from typing import Any, Iterator, Mapping

import yaml

from rfstudy.core.checks import (  # noqa: F401  (public here: rfstudy.core.params.ParamsError, ...)
    SCHEDULER_ADDRESS, SCHEDULER_SCHEMES, ParamsError, scheduler_problem, short)
from rfstudy.core import settings
from rfstudy.core.settings import Settings, validate
from rfstudy.core.validation import CHOICES, allowed, leaves  # noqa: F401  (public here too)
from rfstudy.core.yamlfile import (  # noqa: F401  (public here too: rfstudy.core.params.PARAMS_DIR, ...)
    _CHECKOUT, MAX_FILE_BYTES, MAX_YAML_NODES, PARAMS_DIR, SCHEMA_PROFILE, _read_yaml, _resolve, _schema, _yaml)

_META_KEYS = {"inherit"}


class Params(Mapping):
    """Read-only parameters with attribute access (``p.system.n_tx``); each section a typed settings object."""

    def __init__(self, data: Mapping[str, Any], source: str = "<dict>",
                 _sections: Mapping[str, Settings] | None = None):
        object.__setattr__(self, "_data", dict(data))
        object.__setattr__(self, "source", str(source))
        object.__setattr__(self, "_sections", dict(_sections or {}))

    # Mapping protocol -------------------------------------------------------------------------
    def __getitem__(self, key: str) -> Any:
        """A section is its typed settings object (:mod:`rfstudy.core.settings`, built once per
        Params); a key outside the sections is its value."""
        value = self._data[key]
        if isinstance(value, Mapping):
            if key not in self._sections:
                self._sections[key] = settings.section(key, self._data, self.source)
            return self._sections[key]
        return value

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __getattr__(self, key: str) -> Any:
        try:
            return self[key]
        except KeyError:
            raise AttributeError(f"no parameter '{key}' (from {self.source})") from None

    def __setattr__(self, key, value):
        raise AttributeError("Params are read-only; use rfstudy.core.params.load(..., **overrides)")

    def __reduce__(self):
        # picklable (the study's runs travel to Dask workers): rebuilt from its data, not its attributes
        return (Params, (self._data, self.source))

    def __repr__(self) -> str:
        return f"Params(root from {self.source}: {json.dumps(self.to_dict())[:200]}...)"

    def get_path(self, dotted: str) -> Any:
        node: Any = self
        for part in dotted.split("."):
            node = node[part]
        return node

    def to_dict(self) -> dict:
        return copy.deepcopy(self._data)

    def digest(self, *, exclude: tuple[str, ...] = ("profile",)) -> str:
        """Hash of the effective parameters (the profile's name excluded by default)."""
        data = {k: v for k, v in self._data.items() if k not in exclude}
        blob = json.dumps(data, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def with_overrides(self, **overrides: Any) -> "Params":
        """A validated copy with dotted-key overrides applied."""
        data = self.to_dict()
        _apply_overrides(data, overrides, "<overrides>")
        return Params(data, self.source, _sections=validate(data, self.source))

    # Derived quantities used throughout the library (SI units) ---------------------------------
    @property
    def wavelength(self) -> float:
        """lambda = c / f in metres."""
        return 299_792_458.0 / self._data["system"]["carrier_hz"]

    @property
    def tx_power_w(self) -> float:
        return dbm_to_w(self._data["system"]["tx_power_dbm"])

    @property
    def noise_power_w(self) -> float:
        return dbm_to_w(self._data["system"]["noise_power_dbm"])

    @property
    def sector_half_width(self) -> float:
        """Half width of the sector in radians (pi/3 for the paper)."""
        return math.radians(self._data["system"]["sector_half_width_deg"])


#: the default results root: ``results/`` of the checkout, or of the working directory for an installed package
RESULTS_DIR = _CHECKOUT / "results" if PARAMS_DIR == _CHECKOUT / "params" else Path.cwd() / "results"


def results_folder(params: "Params", root: Path | None = None) -> Path:
    """Where a run of ``params`` writes by default: ``results/<profile>/`` when the parameters are
    exactly those of the profile file they were loaded from (``params.source``), else ``results/<profile>-<digest>/`` (an override, a changed file),
    so runs with other parameters never overwrite each other (:func:`write_params_record`)."""
    root = RESULTS_DIR if root is None else Path(root)
    try:                     # the file the parameters came from, without overrides
        own = load(params.source).digest() == params.digest()
    except ParamsError:      # no such file any more (a dict, a deleted file): its digest
        own = False
    return root / (params.profile if own else f"{params.profile}-{params.digest()[:8]}")


def output_folder(params: "Params", out: str | Path | None = None) -> Path:
    """The results folder of a run, decided in one place for the CLI and the notebooks: ``out``
    when given (the caller's folder, left as it is), else :func:`results_folder`, which gets its
    ``params.yaml`` (:func:`write_params_record`) when it is not the profile's own folder."""
    if out:
        return Path(out)
    folder = results_folder(params)
    if folder.name != params.profile:
        write_params_record(folder, params)
    return folder


def write_params_record(folder: Path, params: "Params") -> Path:
    """``<folder>/params.yaml``: the effective parameters of a results folder (loadable with
    ``--params``), written atomically; the same parameters write the same file."""
    from rfstudy.core import safeio

    text = (f"# the effective parameters of this results folder: profile {params.profile}, hash "
            f"{params.digest()} (from {params.source})\n"
            + yaml.safe_dump(params.to_dict(), sort_keys=True, default_flow_style=None))
    path = Path(folder) / "params.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    safeio.atomic_write(path, lambda f: f.write(text), mode="w")
    return path


def dbm_to_w(dbm: float) -> float:
    return 10.0 ** ((dbm - 30.0) / 10.0)


# Loading ---------------------------------------------------------------------------------------
def _load_raw(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    """The merged raw mapping of ``path`` and its ``inherit`` chain."""
    if path.resolve() in seen:
        raise ParamsError(path, "inherit", "inheritance cycle")
    data = _read_yaml(path)
    parent = data.pop("inherit", None)
    if parent is None:
        return data
    if not isinstance(parent, str) or not parent:
        raise ParamsError(path, "inherit", "must name a profile or a file")
    if parent.endswith((".yaml", ".yml")) or "/" in parent:
        ppath = Path(parent) if Path(parent).is_absolute() else path.parent / parent
    else:
        ppath = PARAMS_DIR / f"{parent}.yaml"
    base = _load_raw(ppath, seen + (path.resolve(),))
    _merge(base, data, path, schema=_schema())
    return base


def _merge(base: dict, update: Mapping, source: Path | str, schema: Mapping, prefix: str = "") -> None:
    """Merge ``update`` into ``base`` in place, checking keys and types against ``schema``."""
    for key, value in update.items():
        dotted = f"{prefix}{key}"
        if not isinstance(key, str):
            raise ParamsError(source, short(dotted), "a parameter name must be text")
        if key not in schema:
            moved = _moved(dotted)
            close = [k for k in schema if k.lower()[:4] == str(key).lower()[:4]]
            hint = (f" here: it moved to '{moved}'" if moved else
                    f" (did you mean '{prefix}{close[0]}'?)" if close else "")
            raise ParamsError(source, dotted, f"unknown parameter{hint}")
        default = schema[key]
        if isinstance(default, dict):
            if not isinstance(value, Mapping):
                raise ParamsError(source, dotted, "must be a mapping of parameters")
            _merge(base.setdefault(key, {}), value, source, default, dotted + ".")
            continue
        if not settings.type_ok(default, value):
            raise ParamsError(source, dotted, f"must be {settings.type_name(default)}, got {short(value)}")
        numbers = value if isinstance(value, list) else [value]
        if (isinstance(default, float) or (isinstance(default, list) and default
                                           and isinstance(default[0], float))):
            if not all(_finite(v) for v in numbers):
                raise ParamsError(source, dotted, f"must be a finite number, got {short(value)}")
        base[key] = float(value) if isinstance(default, float) else copy.deepcopy(value)


#: sections whose keys moved elsewhere: an older profile's key gets the new name in its error
MOVED_SECTIONS = {"ddpm_plus": "plus", "cnn_plus": "plus"}   # the rows, tracks and pre-training both share


def _moved(dotted: str) -> str | None:
    section, _, key = dotted.partition(".")
    new = MOVED_SECTIONS.get(section)
    return f"{new}.{key}" if new and key in _schema().get(new, {}) else None


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(float(value))
    except OverflowError:        # an integer too large for a float
        return False


def _apply_overrides(data: dict, overrides: Mapping[str, Any], source: str) -> None:
    nested: dict = {}
    for dotted, value in overrides.items():
        parts = dotted.replace("__", ".").split(".")
        node = nested
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    _merge(data, nested, source, _schema())


def load(source: str | Path = "paper", **overrides: Any) -> Params:
    """Load a profile name (``"paper"``, ``"quick"``, ``"ci"``) or a YAML path, with overrides.

    Overrides are dotted keys (``**{"system.n_blocks": 100}``) or double-underscore keys
    (``system__n_blocks=100``). Raises :class:`ParamsError` naming the file and the key on a
    missing file, invalid YAML, an unknown key, a wrong type or a value out of range.
    """
    path = _resolve(source)
    data = _load_raw(path)
    # Every profile is a full tree: start from the schema, so a file that does not inherit
    # still gets the defaults, and then re-merge (keys were already checked above).
    full = copy.deepcopy(_schema())
    _merge(full, data, path, _schema())
    # The profile's name is the file's own `profile:`, else the file's name: never a parent's,
    # so a file without `profile:` cannot write into its parent's results/<profile>/ folder.
    full["profile"] = _read_yaml(path).get("profile", path.stem)
    _apply_overrides(full, overrides, f"{path} (overrides)")
    typed = validate(full, f"{path} (overrides)" if overrides else path)
    return Params(full, str(path), _sections=typed)


def parse_overrides(spec: str | Mapping[str, Any] | None, source: str = "<overrides>") -> dict[str, Any]:
    """Overrides from a notebook or command line: a mapping, or ``"a.b=1; c.d=[3, 9]"``.

    Values are parsed as YAML scalars/lists. A YAML flow mapping (``"{a.b: 1}"``) works too.
    """
    if not spec:
        return {}
    if isinstance(spec, Mapping):
        return dict(spec)
    if not isinstance(spec, str):
        raise ParamsError(source, None, f"overrides must be text or a mapping, got {short(spec)}")
    if len(spec) > MAX_FILE_BYTES:
        raise ParamsError(source, None, f"{len(spec)} characters of overrides (limit {MAX_FILE_BYTES})")
    text = spec.strip()
    if text.startswith("{"):
        parsed = _yaml(text, source)
        if not isinstance(parsed, dict):
            raise ParamsError(source, None, f"cannot parse {short(spec)} as a mapping")
        bad = [k for k in parsed if not isinstance(k, str)]
        if bad:
            raise ParamsError(source, short(bad[0]), "a parameter name must be text")
        return parsed
    out: dict[str, Any] = {}
    for item in filter(None, (s.strip() for s in text.split(";"))):
        if "=" not in item:
            raise ParamsError(source, item, "an override must read key=value")
        key, value = item.split("=", 1)
        out[key.strip()] = _yaml(value, source, key.strip())
    return out


def from_notebook(profile: str, params_file: str = "", overrides: Any = None) -> Params:
    """What every notebook's validation cell calls after papermill injects its parameters.

    A positive ``run.torch_threads`` also sets the kernel's own torch threads (the notebooks'
    in-kernel training, notebooks 02-04), as the runner does for every closed-loop run: a 2-thread
    torch process stalls as soon as anything else runs on a 2-core machine (measured: 30 online
    VAE updates at the quick sizes 2.4 s with 1 thread, 20 s with 2, under one other process)."""
    from rfstudy.core.runtime import apply_torch_threads, pin_arithmetic

    pin_arithmetic()   # torch reads its variables at its first operation (NumPy's at import)
    params = load(params_file or profile, **parse_overrides(overrides))
    apply_torch_threads(params)
    return params
