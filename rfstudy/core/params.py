"""Parameter profiles: loading, inheritance, overrides and validation.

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
import itertools
import json
import math
import re
from pathlib import Path
from typing import Any, Iterator, Mapping

import yaml

from rfstudy.core.checks import (  # noqa: F401  (public here: rfstudy.core.params.ParamsError, ...)
    SCHEDULER_ADDRESS, SCHEDULER_SCHEMES, ParamsError, scheduler_problem, short)

PARAMS_DIR = Path(__file__).resolve().parents[2] / "params"
SCHEMA_PROFILE = "paper"
_META_KEYS = {"inherit"}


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


class Params(Mapping):
    """Read-only nested parameters with attribute access (``p.system.n_tx``)."""

    def __init__(self, data: Mapping[str, Any], source: str = "<dict>", _prefix: str = ""):
        object.__setattr__(self, "_data", dict(data))
        object.__setattr__(self, "source", str(source))
        object.__setattr__(self, "_prefix", _prefix)

    # Mapping protocol -------------------------------------------------------------------------
    def __getitem__(self, key: str) -> Any:
        value = self._data[key]
        if isinstance(value, Mapping):
            return Params(value, self.source, f"{self._prefix}{key}.")
        return value

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __getattr__(self, key: str) -> Any:
        try:
            return self[key]
        except KeyError:
            raise AttributeError(f"no parameter '{self._prefix}{key}' (from {self.source})") from None

    def __setattr__(self, key, value):
        raise AttributeError("Params are read-only; use rfstudy.core.params.load(..., **overrides)")

    def __reduce__(self):
        # picklable (the study's runs travel to Dask workers): rebuilt from its data, not its attributes
        return (Params, (self._data, self.source, self._prefix))

    def __repr__(self) -> str:
        return f"Params({self._prefix or 'root'} from {self.source}: {json.dumps(self.to_dict())[:200]}...)"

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
        _validate(data, self.source)
        return Params(data, self.source)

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


def dbm_to_w(dbm: float) -> float:
    return 10.0 ** ((dbm - 30.0) / 10.0)


# Loading ---------------------------------------------------------------------------------------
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


_SCHEMA_CACHE: dict | None = None


def _schema() -> dict:
    global _SCHEMA_CACHE
    if _SCHEMA_CACHE is None:
        _SCHEMA_CACHE = _read_yaml(PARAMS_DIR / f"{SCHEMA_PROFILE}.yaml")
    return _SCHEMA_CACHE


def _type_ok(default: Any, value: Any) -> bool:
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
            return all(_type_ok(default[0], v) for v in value)
        return True
    return isinstance(value, type(default))


def _type_name(default: Any) -> str:
    if isinstance(default, list):
        return f"a list of {_type_name(default[0]) if default else 'values'}"
    return {bool: "true/false", int: "an integer", float: "a number", str: "a string"}.get(
        type(default), type(default).__name__)


def _merge(base: dict, update: Mapping, source: Path | str, schema: Mapping, prefix: str = "") -> None:
    """Merge ``update`` into ``base`` in place, checking keys and types against ``schema``."""
    for key, value in update.items():
        dotted = f"{prefix}{key}"
        if not isinstance(key, str):
            raise ParamsError(source, short(dotted), "a parameter name must be text")
        if key not in schema:
            close = [k for k in schema if k.lower()[:4] == str(key).lower()[:4]]
            hint = f" (did you mean '{prefix}{close[0]}'?)" if close else ""
            raise ParamsError(source, dotted, f"unknown parameter{hint}")
        default = schema[key]
        if isinstance(default, dict):
            if not isinstance(value, Mapping):
                raise ParamsError(source, dotted, "must be a mapping of parameters")
            _merge(base.setdefault(key, {}), value, source, default, dotted + ".")
            continue
        if not _type_ok(default, value):
            raise ParamsError(source, dotted, f"must be {_type_name(default)}, got {short(value)}")
        numbers = value if isinstance(value, list) else [value]
        if (isinstance(default, float) or (isinstance(default, list) and default
                                           and isinstance(default[0], float))):
            if not all(_finite(v) for v in numbers):
                raise ParamsError(source, dotted, f"must be a finite number, got {short(value)}")
        base[key] = float(value) if isinstance(default, float) else copy.deepcopy(value)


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


# Allowed values of the options -------------------------------------------------------------------
# Each option's allowed values are exported once, by the module that uses them; validation reads
# them from there by name ("module:NAME", resolved when a profile is validated), so this module
# imports nothing of the library at import time. A list-valued key (run.methods) must hold only
# allowed values; a dict (METHODS) allows its keys.
CHOICES: dict[str, str] = {
    "system.symbols": "rfstudy.sim.echo:SYMBOLS",
    "system.initial_beams": "rfstudy.sim.scene:INITIAL_BEAMS",
    "scene.log_amp_noise": "rfstudy.sim.scene:LOG_AMP_NOISE",
    "clutter.power_reference": "rfstudy.sim.scene:POWER_REFERENCES",
    "features.echo_input": "rfstudy.estimators.features:ECHO_INPUTS",
    "ddpm.sigma": "rfstudy.models.ddpm:SIGMAS",
    "ddpm.device": "rfstudy.models:DEVICES",
    "cnn.device": "rfstudy.models:DEVICES",
    "beams.weight": "rfstudy.estimators.beams:WEIGHTS",
    "beams.policy": "rfstudy.estimators.beams:POLICIES",
    "kf.mode": "rfstudy.trackers.kalman:MODES",
    "doa.esprit": "rfstudy.estimators.doa:ESPRIT_METHODS",
    "run.methods": "rfstudy.trackers:METHODS",
    "run.executor": "rfstudy.study.executor:EXECUTORS",
    "optim.adam": "rfstudy.models:ADAM_KINDS",
    "ddpm.sampler": "rfstudy.models.sampling:SAMPLERS",
    "run.extra_methods": "rfstudy.trackers:METHODS",
    "sweep.fine_methods": "rfstudy.trackers:METHODS",
    "run.beyond_methods": "rfstudy.trackers:METHODS",
    "ddpm_plus.subspace": "rfstudy.trackers.plus.components:SUBSPACES",
    "ddpm_plus.pretrain_beams": "rfstudy.trackers.plus:PRETRAIN_BEAMS",
    "cnn_plus.pretrain_beams": "rfstudy.trackers.plus:PRETRAIN_BEAMS",
    "ddpm_plus.sigma": "rfstudy.models.ddpm:SIGMAS",
    "ddpm_plus.device": "rfstudy.models:DEVICES",
    "cnn_plus.subspace": "rfstudy.trackers.plus.components:SUBSPACES",
    "cnn_plus.device": "rfstudy.models:DEVICES",
    "stonesoup.detector": "rfstudy.trackers.stonesoup:DETECTORS",
    "stonesoup.coordinates": "rfstudy.trackers.stonesoup:COORDINATES",
    "stonesoup.updater": "rfstudy.trackers.stonesoup:UPDATERS",
}


def allowed(key: str) -> tuple:
    """The allowed values of option ``key`` (a key of :data:`CHOICES`), from the owning module."""
    import importlib

    module, name = CHOICES[key].split(":")
    values = getattr(importlib.import_module(module), name)
    return tuple(values)


def _get(d: dict, dotted: str):
    for part in dotted.split("."):
        d = d[part]
    return d


# Validation of ranges and relations -------------------------------------------------------------

def _diffusion_checks(sec: str, m: dict):
    """Checks shared by the two diffusion sections (``ddpm``, ``ddpm_plus``)."""
    yield f"{sec}.n_steps", m["n_steps"] >= 1, "T_d must be at least 1"
    yield f"{sec}.n_samples", m["n_samples"] >= 1, "K must be at least 1"
    yield f"{sec}.guidance_weight", m["guidance_weight"] >= 0, "w must not be negative"
    yield f"{sec}.tau_start", 0 < m["tau_start"] < 1, "must be in (0, 1)"
    yield f"{sec}.tau_end", m["tau_start"] <= m["tau_end"] < 1, "must be in [tau_start, 1)"
    yield f"{sec}.p_drop", 0 <= m["p_drop"] <= 1, "must be in [0, 1]"
    yield f"{sec}.hidden", m["hidden"] >= 2 ** m["n_levels"], "too small for n_levels halvings"

def _checks(d: dict) -> Iterator[tuple[str, bool, str]]:
    s, sc, cl = d["system"], d["scene"], d["clutter"]
    yield "system.n_tx", s["n_tx"] >= 2, "must be at least 2"
    yield "system.n_rx", s["n_rx"] >= 2, "must be at least 2"
    yield "system.n_slots", s["n_slots"] >= 1, "must be at least 1"
    yield "system.carrier_hz", s["carrier_hz"] > 0, "must be positive"
    yield "system.slot_duration_s", s["slot_duration_s"] > 0, "must be positive"
    yield "system.n_blocks", s["n_blocks"] >= 2, "must be at least 2"
    yield "system.n_train_blocks", 1 <= s["n_train_blocks"], "must be at least 1"
    yield "system.n_train_blocks", s["n_train_blocks"] <= s["n_blocks"], \
        f"L_train = {s['n_train_blocks']} exceeds L = system.n_blocks = {s['n_blocks']}"
    yield "system.n_beams", 1 <= s["n_beams"] <= s["n_tx"], "M_s must be in [1, n_tx]"
    yield "system.codebook_size", s["codebook_size"] >= s["n_beams"], \
        f"codebook of {s['codebook_size']} beams is smaller than M_s = system.n_beams = {s['n_beams']}"
    yield "system.r_min_m", s["r_min_m"] > 0, "must be positive"
    yield "system.r_min_m", s["r_min_m"] < s["r_cell_m"], \
        f"r_min = {s['r_min_m']} m must be below R_cell = system.r_cell_m = {s['r_cell_m']} m"
    yield "system.sector_half_width_deg", 0 < s["sector_half_width_deg"] < 90, "must be in (0, 90)"
    yield "scene.n_targets", sc["n_targets"] >= 1, "Q must be at least 1"
    yield "scene.q_values", len(sc["q_values"]) >= 1 and all(q >= 1 for q in sc["q_values"]), \
        "every Q must be at least 1"
    yield "scene.q_values", all(q < s["n_rx"] for q in sc["q_values"] + [sc["n_targets"]]), \
        "subspace methods need Q < n_rx"
    yield "scene.log_amp_ar", 0 <= sc["log_amp_ar"] < 1, "must be in [0, 1)"
    yield "scene.turn_duration_blocks", sc["turn_duration_blocks"] >= 1, "must be at least 1"
    yield "scene.heading_follow", 0 < sc["heading_follow"] <= 1, "must be in (0, 1]"
    for name, t in sc["types"].items():
        for key in ("turn_prob", "glint_prob", "sign_flip_prob"):
            yield f"scene.types.{name}.{key}", 0 <= t[key] <= 1, "a probability must be in [0, 1]"
        yield f"scene.types.{name}.phase_ar", 0 <= t["phase_ar"] < 1, "must be in [0, 1)"
        for key in ("speed_mps", "turn_std_deg", "log_amp_std_db", "phase_velocity_std_deg"):
            yield f"scene.types.{name}.{key}", t[key] >= 0, "must not be negative"
    yield "clutter.n_patches", cl["n_patches"] >= 0, "must not be negative"
    yield "clutter.ar_coef", 0 <= cl["ar_coef"] < 1, "must be in [0, 1)"
    yield "clutter.doppler_std_hz", cl["doppler_std_hz"] >= 0, "must not be negative"
    yield "features.ema_rate", 0 < d["features"]["ema_rate"] <= 1, "must be in (0, 1]"
    for model in ("vae", "ddpm", "cnn", "ddpm_plus", "cnn_plus"):
        m = d[model]
        yield f"{model}.lr", m["lr"] > 0, "must be positive"
        yield f"{model}.epochs_per_block", m["epochs_per_block"] >= 0, "must not be negative"
        yield f"{model}.buffer_size", m["buffer_size"] >= 1, "must be at least 1"
        yield f"{model}.batch_size", m["batch_size"] >= 1, "must be at least 1"
    yield "vae.latent_dim", d["vae"]["latent_dim"] >= 1, "must be at least 1"
    yield from _diffusion_checks("ddpm", d["ddpm"])
    yield "kf.gate_prob", 0 <= d["kf"]["gate_prob"] < 1, "must be in [0, 1) (0 = no gate)"
    st = d["stonesoup"]
    for key in ("meas_std_angle_deg", "meas_std_distance_m", "truth_meas_std_angle_deg",
                "truth_meas_std_distance_m", "init_rate_std_angle_deg_s", "init_rate_std_distance_mps",
                "init_speed_std_mps"):
        yield f"stonesoup.{key}", st[key] > 0, "must be positive"
    for key in ("accel_std_angle_deg_s2", "accel_std_distance_mps2", "accel_std_xy_mps2"):
        yield f"stonesoup.{key}", st[key] >= 0, "must not be negative"
    yield "stonesoup.gate_prob", 0 < st["gate_prob"] <= 1, "must be in (0, 1] (1 = no gate)"
    yield "stonesoup.prob_detect", 0 < st["prob_detect"] < 1, "must be in (0, 1)"
    yield "stonesoup.confirm_m", 1 <= st["confirm_m"] <= st["confirm_n"], "M must be in [1, confirm_n]"
    yield "stonesoup.delete_misses", st["delete_misses"] >= 1, "must be at least 1"
    yield "stonesoup.jpda_max_q", st["jpda_max_q"] >= 0, "must not be negative (0 = no limit)"
    yield "doa.music_grid", d["doa"]["music_grid"] >= 16, "must be at least 16"
    yield "metrics.eta", d["metrics"]["eta"] >= 0, "must not be negative"
    yield "metrics.gospa_c_deg", d["metrics"]["gospa_c_deg"] > 0, "must be positive"
    yield "metrics.gospa_p", d["metrics"]["gospa_p"] >= 1, "must be at least 1"
    sw = d["sweep"]
    yield "sweep.offsets_db", len(sw["offsets_db"]) >= 1, "needs at least one offset"
    yield "sweep.clutter_dbm", len(sw["clutter_dbm"]) >= 1, "needs at least one clutter power"
    for key in ("offsets_db", "coarse_offsets_db", "clutter_dbm"):
        yield f"sweep.{key}", len(set(sw[key])) == len(sw[key]), "values must be distinct"
    yield "sweep.detection_tol_deg", sw["detection_tol_deg"] > 0, "must be positive"
    yield "sweep.crb_every", sw["crb_every"] >= 1, "must be at least 1"
    for sec in ("ddpm_plus", "cnn_plus"):
        m = d[sec]
        yield f"{sec}.gate_deg", m["gate_deg"] > 0, "must be positive"
        yield f"{sec}.reacquire_blocks", m["reacquire_blocks"] >= 0, "must not be negative"
        yield f"{sec}.reacquire_illumination", m["reacquire_illumination"] >= 0, "must not be negative"
        lo_hi = m["prior_noise_deg"]
        yield f"{sec}.prior_noise_deg", len(lo_hi) == 2 and 0 <= lo_hi[0] <= lo_hi[1], \
            "must be [low, high] with 0 <= low <= high"
        yield f"{sec}.prior_noise_m", m["prior_noise_m"] >= 0, "must not be negative"
        yield f"{sec}.prior_correlation", -1 <= m["prior_correlation"] <= 1, "must be in [-1, 1]"
        yield f"{sec}.prior_scenes", m["prior_scenes"] >= 1, "must be at least 1"
        yield f"{sec}.pretrain_scenes", m["pretrain_scenes"] >= 0, "must not be negative"
        yield f"{sec}.pretrain_seed", (m["pretrain_scenes"] == 0 and not m["validate_echo"]) or m["pretrain_seed"] > max(d["seeds"]), \
            "pre-training and prior scenes must have seeds above every evaluation seed"
        yield f"{sec}.pretrain_blocks", m["pretrain_blocks"] >= 0, "must not be negative"
        yield f"{sec}.pretrain_epochs", m["pretrain_epochs"] >= 0, "must not be negative"
        yield f"{sec}.pretrain_rollouts", m["pretrain_rollouts"] >= 0, "must not be negative"
        yield f"{sec}.rehearsal_rows", 0 <= m["rehearsal_rows"] <= m["buffer_size"], \
            f"must be in 0..{sec}.buffer_size"
    yield from _diffusion_checks("ddpm_plus", d["ddpm_plus"])
    yield "cnn_plus.kernel_size", d["cnn_plus"]["kernel_size"] % 2 == 1, "must be odd and positive"
    both = sorted(set(d["run"]["methods"]) & set(d["run"]["extra_methods"]))
    yield "run.extra_methods", not both, f"method(s) {both} already in run.methods"
    yield "run.checkpoint_every", d["run"]["checkpoint_every"] >= 1, "must be at least 1"
    yield "run.keep_checkpoints", d["run"]["keep_checkpoints"] >= 1, "must be at least 1"
    dd = d["ddpm"]
    yield "ddpm.sample_steps", 0 <= dd["sample_steps"] <= dd["n_steps"], "must be in 0..ddpm.n_steps (0 = T_d)"
    yield "ddpm.ddim_eta", 0 <= dd["ddim_eta"] <= 1, "must be in [0, 1]"
    yield "run.workers", d["run"]["workers"] >= 0, "must not be negative (0 = one per core)"
    problem = scheduler_problem(d["run"]["scheduler"])
    yield "run.scheduler", problem is None, problem
    yield "seeds", len(d["seeds"]) >= 1, "needs at least one seed"
    for key in DISTINCT_LISTS:               # lists that are sets: a repeated entry would repeat runs
        values = _get(d, key)
        twice = sorted({v for v in values if values.count(v) > 1}, key=str)
        yield key, not twice, f"values must be distinct, got {short(twice[0] if len(twice) == 1 else twice)} twice"
    for key in CHOICES:                      # option values: the owning module's list (CHOICES)
        value, known = _get(d, key), allowed(key)
        values = value if isinstance(value, list) else [value]
        bad = [v for v in values if v not in known]
        if isinstance(value, list):
            yield key, not bad, f"unknown value(s) {bad}; known: {', '.join(map(str, known))}"
        else:
            yield key, not bad, f"must be one of {', '.join(map(str, known))}, got {value!r}"


# Every size has a range. STUDY DECISION: the upper bounds lie far above any study of the paper's
# kind and below what would exhaust a machine or never end; rfstudy.core.budget then estimates the run's
# memory against this machine's RAM. Sizes are integers; seeds are 32-bit non-negative integers.
SIZE_RANGES: dict[str, tuple[int, int]] = {
    "system.n_tx": (2, 4096), "system.n_rx": (2, 4096), "system.n_slots": (1, 65536),
    "system.n_blocks": (2, 1_000_000), "system.n_train_blocks": (1, 1_000_000),
    "system.n_beams": (1, 4096), "system.codebook_size": (1, 65536),
    "scene.n_targets": (1, 1000), "scene.turn_duration_blocks": (1, 1_000_000),
    "clutter.n_patches": (0, 100_000),
    "vae.latent_dim": (1, 65536), "vae.hidden": (1, 65536), "vae.epochs_per_block": (0, 10_000),
    "vae.buffer_size": (1, 10_000_000), "vae.batch_size": (1, 1_000_000),
    "ddpm.hidden": (1, 65536), "ddpm.n_levels": (1, 16), "ddpm.epochs_per_block": (0, 10_000),
    "ddpm.n_steps": (1, 100_000), "ddpm.n_samples": (1, 1_000_000),
    "ddpm.buffer_size": (1, 10_000_000), "ddpm.batch_size": (1, 1_000_000),
    "ddpm.time_embed_dim": (1, 65536),
    "cnn.epochs_per_block": (0, 10_000), "cnn.batch_size": (1, 1_000_000),
    "cnn.buffer_size": (1, 10_000_000), "cnn.kernel_size": (1, 1025),
    "doa.music_grid": (16, 1 << 24), "metrics.gospa_p": (1, 100),
    "run.checkpoint_every": (1, 1_000_000), "run.keep_checkpoints": (1, 1000),
    "run.torch_threads": (0, 1024), "run.workers": (0, 1024),
}
LIST_RANGES: dict[str, tuple[int, int, int]] = {   # key: (min length, max length, max element)
    "seeds": (1, 1000, 2**32 - 1), "scene.q_values": (1, 100, 1000),
}
DEFAULT_SIZE_RANGE = (0, 1_000_000)   # an integer parameter not listed above (added later)
# Physical values: finite (every float is, see _merge) and within these bounds.
FLOAT_RANGES: dict[str, tuple[float, float]] = {
    "system.carrier_hz": (1.0, 1e15), "system.slot_duration_s": (1e-12, 1e3),
    "system.tx_power_dbm": (-300.0, 300.0), "system.noise_power_dbm": (-300.0, 300.0),
    "system.reflectivity_offset_db": (-300.0, 300.0), "clutter.total_power_dbm": (-300.0, 300.0),
    "system.r_cell_m": (0.0, 1e7), "scene.acceleration_std_mps2": (0.0, 1e4),
    "scene.heading_jitter_deg": (0.0, 360.0), "scene.glint_aspect_deg": (0.0, 180.0),
    "features.ema_eps": (1e-30, 1.0), "ddpm.guidance_weight": (0.0, 1e6),
}
PROFILE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+-]{0,63}")
# Lists that are sets (which runs exist, which methods run): each value at most once. A repeated
# seed would double every row of the study table, a repeated Q or method every run of it.
# (sweep.offsets_db, sweep.coarse_offsets_db and sweep.clutter_dbm are checked with the sweep.)
DISTINCT_LISTS = ("seeds", "scene.q_values", "run.methods", "run.extra_methods", "run.beyond_methods",
                  "sweep.fine_methods")

def leaves(tree: dict, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``(dotted key, value)`` of every leaf of a nested parameter mapping."""
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def _range_checks(d: dict) -> Iterator[tuple[str, bool, str]]:
    """Ranges of every size (integer), list and physical value; the profile's name."""
    for dotted, value in leaves(d):
        if isinstance(value, int) and not isinstance(value, bool):
            lo, hi = SIZE_RANGES.get(dotted, DEFAULT_SIZE_RANGE)
            yield dotted, lo <= value <= hi, f"must be in [{lo}, {hi}], got {short(value)}"
        elif dotted in LIST_RANGES:
            lo, hi, top = LIST_RANGES[dotted]
            yield dotted, lo <= len(value) <= hi, f"needs {lo} to {hi} entries, got {len(value)}"
            bad = [v for v in value if not 0 <= v <= top]
            yield dotted, not bad, f"every entry must be in [0, {top}], got {short(bad[0] if bad else None)}"
        elif dotted in FLOAT_RANGES:
            lo, hi = FLOAT_RANGES[dotted]
            yield dotted, lo <= value <= hi, f"must be in [{lo:g}, {hi:g}], got {short(value)}"
    yield "cnn.kernel_size", d["cnn"]["kernel_size"] % 2 == 1, "must be odd ('same' padding)"
    name = d.get("profile")
    yield "profile", isinstance(name, str) and bool(PROFILE_NAME.fullmatch(name)) and ".." not in name, \
        (f"must be a plain name (letters, digits, _ . + -; no path separators, no '..'), got {short(name)}; "
         "it names the output folder results/<profile>/")


def _validate(data: dict, source: str | Path) -> None:
    for key, ok, message in itertools.chain(_range_checks(data), _checks(data)):
        if not ok:
            raise ParamsError(source, key, message)
    from rfstudy.core import budget  # late import: the memory estimate reads the validated sizes

    too_big = budget.memory_refusal(data)
    if too_big:
        raise ParamsError(source, *too_big)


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
    _validate(full, f"{path} (overrides)" if overrides else path)
    return Params(full, str(path))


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
