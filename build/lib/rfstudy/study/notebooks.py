"""The one ordered list of notebooks, read by the regeneration command and by the tests."""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from rfstudy.core import safeio
from rfstudy.core.params import short

NOTEBOOK_DIR = Path(__file__).resolve().parents[2] / "notebooks"


@dataclass(frozen=True)
class Notebook:
    name: str                     # file stem in notebooks/
    figures: tuple[str, ...]      # figure stems it must save under <out>/figures/ (PNG and PDF)

    @property
    def path(self) -> Path:
        return NOTEBOOK_DIR / f"{self.name}.ipynb"


NOTEBOOKS: tuple[Notebook, ...] = (
    Notebook("01_system_model", ("system_beampatterns", "system_trajectories", "system_reflectivity",
                                 "system_echo", "system_angle_doppler", "system_link_budget")),
    Notebook("01b_classical_estimators", ("classical_block_view",)),
    Notebook("02_vae", ("vae_elbo", "vae_reconstructions", "vae_latents", "vae_energy")),
    Notebook("03_ddpm", ("ddpm_schedule", "ddpm_loss", "ddpm_samples", "ddpm_guidance", "ddpm_fewstep")),
    Notebook("04_beam_selection", ("beam_scores", "beams_over_time", "echo_energy", "beam_policies",
                                   "beam_policies_echo")),
    Notebook("05_evaluation", ("rsse_over_blocks", "rsse_vs_q", "gospa", "rsse_over_blocks_second")),
    Notebook("06_sensing_regimes", ("regimes_map", "regimes_detection")),
    Notebook("07_beyond_the_paper", ("beyond_ablation", "beyond_regimes")),
)


def existing() -> tuple[Notebook, ...]:
    """The notebooks of the ordered list that exist so far."""
    return tuple(nb for nb in NOTEBOOKS if nb.path.exists())


class NotebookArgumentError(ValueError):
    """A notebook selector or a notebook parameter that cannot be used; one line, naming it."""


def number(nb: Notebook) -> str:
    """The notebook's number, its name up to the first ``_`` (``01``, ``01b``, ``05``)."""
    return nb.name.split("_", 1)[0]


def select(selectors: list[str] | tuple[str, ...]) -> tuple[Notebook, ...]:
    """The notebooks ``regenerate --only`` names, in the list's order (all of them for no selector).

    A selector is a notebook's number (``01`` is ``01_system_model`` only, never ``01b``), its name,
    or its file (``notebooks/05_evaluation.ipynb``). One that is empty or names no notebook is an
    error, so a typo never runs nothing (or everything) and exits 0."""
    have = existing()
    if not selectors:
        return have
    chosen: set[str] = set()
    for raw in selectors:
        sel = str(raw).strip()
        if sel.endswith(".ipynb"):
            sel = Path(sel).name[: -len(".ipynb")]
        if not sel:
            raise NotebookArgumentError(f"--only {raw!r}: empty; name a notebook by its number (01, 01b, 05) "
                                        "or its name")
        hits = [nb for nb in NOTEBOOKS if sel in (nb.name, number(nb))]
        if not hits:
            raise NotebookArgumentError(f"--only {short_text(raw)}: no such notebook; known: "
                                        + ", ".join(nb.name for nb in have))
        missing = [nb for nb in hits if nb not in have]
        if missing:
            raise NotebookArgumentError(f"--only {short_text(raw)}: {missing[0].path} does not exist")
        chosen.update(nb.name for nb in hits)
    return tuple(nb for nb in have if nb.name in chosen)


def short_text(text: str, limit: int = 60) -> str:
    text = repr(str(text))
    return text if len(text) <= limit else text[: limit - 3] + "..."


# Notebook parameters (regenerate -p NAME=VALUE) ------------------------------------------------------
# Checked against each notebook's parameters cell before any kernel or cluster starts: the type is
# the cell's annotation (papermill's inferred type), the range what its comment states in these
# words: "non-negative", "positive", "at least N", "at most N", "from N to M" (a bound that names
# another parameter, "at most T_d", is left to the notebook).
_BOUNDS = (
    (re.compile(r"\bnon-negative\b"), lambda m: (0.0, None, False)),
    (re.compile(r"(?<!non-)\bpositive\b"), lambda m: (0.0, None, True)),
    (re.compile(r"\bat least (-?\d+(?:\.\d+)?)\b"), lambda m: (float(m[1]), None, False)),
    (re.compile(r"\bat most (-?\d+(?:\.\d+)?)\b(?!\s*[-+*/])"), lambda m: (None, float(m[1]), False)),
    (re.compile(r"\bfrom (-?\d+(?:\.\d+)?) to (-?\d+(?:\.\d+)?)\b(?!\s*[-+*/])"),
     lambda m: (float(m[1]), float(m[2]), False)),
    (re.compile(r"\bfrom (-?\d+(?:\.\d+)?) to\b"), lambda m: (float(m[1]), None, False)),
)
_TYPES = {"int": "an integer", "float": "a number", "str": "text", "bool": "True/False", "dict": "a mapping",
          "list": "a list", "list[int]": "a list of integers", "list[float]": "a list of numbers",
          "list[str]": "a list of text values"}


def _is(kind: str, value) -> bool:
    if kind == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        try:
            return math.isfinite(float(value))
        except OverflowError:        # an integer too large for a float
            return False
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "dict":
        return isinstance(value, dict)
    if kind == "list":
        return isinstance(value, list)
    if kind.startswith("list[") and kind.endswith("]"):
        return isinstance(value, list) and all(_is(kind[5:-1], v) for v in value)
    return True


def _bounds(help_text: str) -> tuple[float | None, float | None, bool]:
    """``(low, high, low exclusive)`` stated by a parameter's comment (None: no bound)."""
    lo = hi = None
    strict = False
    text = (help_text or "").lower()
    for pattern, make in _BOUNDS:
        m = pattern.search(text)
        if m:
            a, b, s = make(m)
            if a is not None and (lo is None or a > lo):
                lo, strict = a, s
            if b is not None and (hi is None or b < hi):
                hi = b
    return lo, hi, strict


def check_value(notebook: str, name: str, spec: Mapping, value, raw_text: str | None = None):
    """``value`` of parameter ``name`` as the notebook takes it, or :class:`NotebookArgumentError`
    naming the parameter and the notebook. A text parameter takes the text as written
    (``-p second_study={system.reflectivity_offset_db: 40}`` is the text, as the notebook parses it)."""
    kind = str(spec.get("inferred_type_name") or "None").replace(" ", "")
    if kind == "str":
        if isinstance(value, str):
            return value
        return raw_text if raw_text is not None else json.dumps(value)
    if kind not in _TYPES:                   # no annotation: the notebook's own business
        return value
    shown = short_text(raw_text) if raw_text is not None else short(value)
    if not _is(kind, value):
        raise NotebookArgumentError(f"-p {name}: notebook {notebook} takes {_TYPES[kind]} ({kind}) for {name}, "
                                    f"got {shown}")
    numbers = value if isinstance(value, list) else [value]
    if kind in ("int", "float", "list[int]", "list[float]"):
        lo, hi, strict = _bounds(spec.get("help", ""))
        for v in numbers:
            if (lo is not None and (v <= lo if strict else v < lo)) or (hi is not None and v > hi):
                what = short_text(str(spec.get("help", "")).strip(), 120)
                raise NotebookArgumentError(f"-p {name}: notebook {notebook} takes {what} for {name}, got {shown}")
    return value


def notebook_parameters(notebooks, values: Mapping[str, object], raw: Mapping[str, str] | None = None,
                        reserved: tuple[str, ...] = ()) -> dict[str, dict]:
    """``{notebook name: {parameter: value}}``: each notebook's share of ``values`` (the ``-p``
    parameters), checked against its parameters cell (papermill's ``inspect_notebook``). A name
    that no notebook of ``notebooks`` declares, a value of another type or outside the range the
    cell's comment states is a :class:`NotebookArgumentError`. ``raw``: the text of each value
    as written (for text parameters). ``reserved``: names the command sets itself (not offered)."""
    import papermill as pm

    raw = raw or {}
    declared = {nb.name: pm.inspect_notebook(str(nb.path)) for nb in notebooks}
    for name in values:
        if not any(name in d for d in declared.values()):
            offered = sorted({k for d in declared.values() for k in d} - set(reserved))
            listing = ", ".join(offered)
            if len(listing) > 200:
                listing = listing[:197] + "..."
            which = (f"notebook {notebooks[0].name} does not declare it (it takes" if len(notebooks) == 1
                     else "no selected notebook declares it (they take")
            raise NotebookArgumentError(f"-p {short_text(name)[1:-1]}: {which}: {listing or 'nothing'}; "
                                        "see papermill --help-notebook)")
    out: dict[str, dict] = {}
    for nb in notebooks:
        d = declared[nb.name]
        out[nb.name] = {k: check_value(nb.name, k, d[k], v, raw.get(k)) for k, v in values.items() if k in d}
    return out


def record_summary(out_dir, name: str, values: Mapping[str, float]) -> Path:
    """Write a notebook's summary numbers to ``<out_dir>/tables/<name>.summary.json``, atomically.

    ``values`` maps a key to a number (converted with ``float``; NaN and infinities are written
    as ``null``); tests/test_notebook_numbers.py asserts them. Returns the file's path.
    """
    tables = Path(out_dir) / "tables"
    tables.mkdir(parents=True, exist_ok=True)
    clean = {}
    for key, value in values.items():
        v = float(value)
        clean[str(key)] = v if math.isfinite(v) else None
    path = tables / f"{name}.summary.json"
    safeio.write_text(path, json.dumps(clean, indent=1, sort_keys=True) + "\n")   # unique temp name
    return path


def read_summary(out_dir, name: str) -> dict[str, float | None]:
    """The values :func:`record_summary` wrote for notebook ``name``."""
    return json.loads((Path(out_dir) / "tables" / f"{name}.summary.json").read_text())
