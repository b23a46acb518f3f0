"""Figures as functions of tidy tables. Sub-modules hold each notebook's figures; this module
holds what they share: the output folder, the style, and saving a figure (PNG and PDF) or a table
(CSV), both atomically."""
from __future__ import annotations

import os
from pathlib import Path

import matplotlib

if not os.environ.get("DISPLAY") and "inline" not in matplotlib.get_backend():
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from rfstudy.core import safeio  # noqa: E402

METHOD_COLORS = {"ddpm": "C3", "cnn": "C1", "kf": "C2", "music": "C0", "esprit": "C4",
                 "stonesoup_gnn": "C5", "stonesoup_jpda": "C6", "ddpm_plus": "C8", "cnn_plus": "C9", "cv": "C7",
                 "genie_cv": "k", "music_clutter": "navy", "esprit_clutter": "darkmagenta"}
METHOD_LABELS = {"ddpm": "C-DDPM", "cnn": "CNN", "kf": "KF", "music": "MUSIC", "esprit": "ESPRIT",
                 "stonesoup_gnn": "Stone Soup GNN", "stonesoup_jpda": "Stone Soup JPDA", "ddpm_plus": "DDPM+",
                 "cnn_plus": "CNN+", "cv": "gated CV",
                 "music_clutter": "MUSIC, clutter fit out", "esprit_clutter": "ESPRIT, clutter fit out"}
TYPE_COLORS = {"pedestrian": "C0", "car": "C1", "drone": "C2"}


#: how figure titles say a parameter override in words: dotted key -> (words, unit format)
_OVERRIDE_WORDS = {"system.reflectivity_offset_db": ("reflectivity offset", "{:+g} dB"),
                   "clutter.total_power_dbm": ("clutter", "{:g} dBm"),
                   "scene.n_targets": ("Q =", "{:g}")}


def describe(overrides) -> str:
    """An override mapping (a dict, or its YAML text as the notebooks' parameters hold it) in words
    for a figure title: ``{system.reflectivity_offset_db: 100}`` -> ``reflectivity offset +100 dB``;
    a clutter power of -150 dBm or less reads ``no clutter``; other keys are written as
    ``key = value``."""
    from rfstudy.core.params import parse_overrides

    items = parse_overrides(overrides) if isinstance(overrides, str) else dict(overrides or {})
    words = []
    for key, value in items.items():
        if key == "clutter.total_power_dbm" and float(value) <= -150:
            words.append("no clutter")
        elif key in _OVERRIDE_WORDS and isinstance(value, (int, float)):
            name, fmt = _OVERRIDE_WORDS[key]
            words.append(f"{name} {fmt.format(float(value))}")
        else:
            words.append(f"{key} = {value}")
    return ", ".join(words) if words else "the profile's parameters"


def regime(params) -> str:
    """The link budget of ``params`` in words for a figure title (``reflectivity offset +0 dB,
    clutter -60 dBm``; a clutter power of -150 dBm or less reads ``no clutter``)."""
    return describe({"system.reflectivity_offset_db": float(params.system.reflectivity_offset_db),
                     "clutter.total_power_dbm": float(params.clutter.total_power_dbm)})


def output_dir(out_dir: str | os.PathLike | None, params) -> Path:
    """The results folder of a run: ``out_dir``, or by default ``results/<profile>/`` (or
    ``results/<profile>-<digest>/`` with a ``params.yaml`` when the parameters are not the
    profile's own: :func:`rfstudy.core.params.output_folder`), with ``figures/`` and ``tables/``."""
    from rfstudy.core.params import output_folder

    root = output_folder(params, out_dir)
    _PROVENANCE[str(root.resolve())] = {"profile": params.profile, "params_digest": params.digest(),
                                        "commit": _commit()}
    for sub in ("figures", "tables"):
        (root / sub).mkdir(parents=True, exist_ok=True)
        safeio.remove_stale_temps(root / sub)   # left by a writer that was killed (never a live one's)
    return root


#: what made the results folders this process writes (output_dir registers it): profile, parameter hash, commit
_PROVENANCE: dict[str, dict] = {}


def _commit() -> str | None:
    from rfstudy.study.store import git_commit

    return git_commit()


def provenance(out) -> dict:
    """The profile, parameter hash and commit registered for results folder ``out`` ({} if none)."""
    return dict(_PROVENANCE.get(str(Path(out).resolve()), {}))


def save_table(table, out: Path, name: str, *, index: bool = False) -> Path:
    """Write the DataFrame ``table`` as ``<out>/tables/<name>`` (CSV) atomically: a reader, or a
    second notebook run sharing ``out``, sees the old file or the new one, never a half-written one."""
    path = Path(out) / "tables" / name
    path.parent.mkdir(parents=True, exist_ok=True)
    safeio.atomic_write(path, lambda f: table.to_csv(f, index=index), mode="w")
    meta = provenance(out)
    if meta:     # the table's record: what made it
        import json

        safeio.atomic_write(path.with_name(f"{path.stem}.meta.json"),
                            lambda f: f.write(json.dumps({"table": name, **meta}, indent=1)), mode="w")
    return path


def savefig(fig, out: Path, name: str) -> list[Path]:
    """Save ``fig`` as ``<out>/figures/<name>.png`` and ``.pdf`` (atomically: temp file, then rename)."""
    paths = []
    for ext in ("png", "pdf"):
        path = Path(out) / "figures" / f"{name}.{ext}"
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = safeio.temp_path(path)   # unique to this writer: two processes may share `out`
        try:
            fig.savefig(tmp, format=ext, dpi=150, bbox_inches="tight", metadata=_figure_metadata(out, name, ext))
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        paths.append(path)
    return paths


def _figure_metadata(out, name: str, ext: str) -> dict:
    """PNG text chunks / PDF info of a figure: its name and what made it (:func:`provenance`)."""
    meta = provenance(out)
    what = ", ".join(f"{k} {v}" for k, v in meta.items())
    if ext == "png":
        return {"Title": name, "Software": "rfstudy", "Description": what}
    return {"Title": name, "Creator": "rfstudy", "Subject": what}


def style() -> None:
    """The study's plotting style (seaborn whitegrid, readable sizes)."""
    import seaborn as sns

    sns.set_theme(style="whitegrid", context="notebook")
    plt.rcParams.update({"figure.dpi": 100, "savefig.dpi": 150, "axes.titlesize": "medium"})
