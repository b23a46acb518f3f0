"""The one ordered list of notebooks, read by the regeneration command and by the tests."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from rfstudy import safeio

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"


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
