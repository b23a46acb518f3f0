"""How far the ci numbers move when the arithmetic changes, and how far a real change moves them.

``python tests/arithmetic_spread.py [--out DIR] [--jobs 2] [--write tests/ci_spread.json]``

Runs ``python -m rfstudy regenerate --profile ci`` once per *setting* below, each in its own
results folder, and compares every notebook's summary numbers (``tables/*.summary.json``) with the
reference setting (the portable arithmetic of rfstudy.core.runtime, as ``make test`` runs):

* **arithmetic settings** change only how the same sums are rounded: torch's kernels at the
  ``default`` instruction level instead of AVX2, oneMKL's native dispatch instead of its
  reproducible AVX2 branch (``RFSTUDY_ARITHMETIC=native``), oneMKL's SSE2 ``COMPATIBLE`` branch,
  two torch threads instead of one, oneDNN held to SSE4.1, NumPy's SIMD loops at the X86_V2 baseline, and NumPy's OpenBLAS on
  another CPU's kernel (``OPENBLAS_CORETYPE``; the kernels an AVX-512 machine would pick cannot run
  here, these stand in for them). A repeat of the reference shows what is exact on one machine.
* **real changes** change the algorithm: one more DDPM/CNN/VAE epoch per block, another seed
  stream, a conditioner-drop probability of 0.06 instead of 0.05 in the DDPM's loss, a DDPM
  learning rate 10 % higher. The tolerances must let every arithmetic setting pass and
  catch every real change.

Prints, per notebook, the largest relative deviation of each setting, and which real changes the
tolerances of tests/test_notebook_numbers.py catch. ``--write`` records the arithmetic spread
(per key: the largest deviation over the settings) that those tolerances derive from.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

REFERENCE = "portable"
# name -> (environment changes, --set overrides)
ARITHMETIC: dict[str, tuple[dict[str, str], list[str]]] = {
    "portable": ({}, []),
    "portable-repeat": ({}, []),
    "aten-default": ({"ATEN_CPU_CAPABILITY": "default"}, []),
    "native": ({"RFSTUDY_ARITHMETIC": "native"}, []),
    "mkl-compatible": ({"MKL_CBWR": "COMPATIBLE"}, []),
    "torch-2-threads": ({}, ["run.torch_threads=2"]),
    "onednn-sse41": ({"ONEDNN_MAX_CPU_ISA": "SSE41"}, []),
    "numpy-simd-v2": ({"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"}, []),
    "openblas-sandybridge": ({"OPENBLAS_CORETYPE": "Sandybridge"}, []),
}
REAL: dict[str, tuple[dict[str, str], list[str]]] = {
    "one-more-epoch": ({}, ["ddpm.epochs_per_block=2", "cnn.epochs_per_block=2", "vae.epochs_per_block=2",
                           "plus.pretrain_epochs=3"]),
    "another-seed-stream": ({}, ["seeds=[1]"]),
    "ddpm-p-drop": ({}, ["ddpm.p_drop=0.06"]),
    "ddpm-lr": ({}, ["ddpm.lr=2.2e-4"]),
}


def regenerate(out: Path, env_changes: dict[str, str], sets: list[str]) -> tuple[int, float, str]:
    env = {**os.environ, **env_changes}
    cmd = [sys.executable, "-m", "rfstudy", "regenerate", "--profile", "ci", "--out", str(out), "--force",
           "--set", "run.workers=1"]   # how, not what (never changes a number): 2 settings side by side on 2 cores
    for s in sets:
        cmd += ["--set", s]
    t0 = time.monotonic()
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
    return r.returncode, time.monotonic() - t0, (r.stdout + r.stderr)[-1500:]


def summaries(out: Path) -> dict[str, dict[str, float | None]]:
    return {p.name.removesuffix(".summary.json"): json.loads(p.read_text())
            for p in sorted((out / "tables").glob("*.summary.json"))}


def deviation(got, want) -> float:
    """Relative deviation (absolute below 1e-12 in magnitude); inf when one side is missing/None."""
    if got is None or want is None:
        return 0.0 if got is want else math.inf
    if got == want:
        return 0.0
    return abs(got - want) / max(abs(want), 1e-12)


def compare(ref: dict, other: dict) -> dict[str, dict[str, float]]:
    """Per notebook, per key: the relative deviation of ``other`` from ``ref``."""
    out = {}
    for name, want in ref.items():
        got = other.get(name, {})
        out[name] = {k: deviation(got.get(k), v) if k in got else math.inf for k, v in want.items()}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="/tmp/rfstudy-spread", help="one results folder per setting below this")
    ap.add_argument("--jobs", type=int, default=2, help="settings run side by side")
    ap.add_argument("--only", action="append", default=[], help="run only these settings (default: all)")
    ap.add_argument("--reuse", action="store_true", help="reuse finished settings' folders")
    ap.add_argument("--write", default="", help="write the measured spread to this JSON file")
    a = ap.parse_args(argv)
    root = Path(a.out)
    settings = {**ARITHMETIC, **REAL}
    chosen = [s for s in settings if not a.only or s in a.only or s == REFERENCE]

    def one(name):
        out = root / name
        if a.reuse and (out / "tables").is_dir() and summaries(out):
            return name, 0, 0.0, "reused"
        env, sets = settings[name]
        return (name, *regenerate(out, env, sets))

    with ThreadPoolExecutor(max(1, a.jobs)) as pool:
        for name, rc, seconds, tail in pool.map(one, chosen):
            print(f"{name:22s} exit {rc}  {seconds:6.0f} s", flush=True)
            if rc:
                print(tail)
                return 1

    ref = summaries(root / REFERENCE)
    from test_notebook_numbers import tolerance   # the tests' tolerance rule, from the spread file

    spread: dict[str, dict[str, float]] = {nb: {k: 0.0 for k in keys} for nb, keys in ref.items()}
    print(f"\nlargest relative deviation from '{REFERENCE}', per notebook (keys that moved / keys)")
    for name in [s for s in chosen if s in ARITHMETIC and s != REFERENCE]:
        dev = compare(ref, summaries(root / name))
        cells = []
        for nb, keys in dev.items():
            for k, v in keys.items():
                spread[nb][k] = max(spread[nb][k], v)
            cells.append(f"{nb[:3]} {max(keys.values(), default=0.0):.1e} ({sum(v > 0 for v in keys.values())}/{len(keys)})")
        print(f"  {name:22s} " + "  ".join(cells))
    print("\nreal changes: keys outside the tests' tolerances / keys, per notebook")
    for name in [s for s in chosen if s in REAL]:
        dev = compare(ref, summaries(root / name))
        cells = [f"{nb[:3]} {sum(v > tolerance(nb, k, spread) for k, v in keys.items())}/{len(keys)}"
                 for nb, keys in dev.items()]
        print(f"  {name:22s} " + "  ".join(cells))
    if a.write:
        Path(a.write).write_text(json.dumps({
            "measured": time.strftime("%Y-%m-%d"), "reference": REFERENCE,
            "settings": [s for s in chosen if s in ARITHMETIC],
            "cpu": _cpu(), "spread": spread}, indent=1, sort_keys=True) + "\n")
        print(f"\nwrote {a.write}")
    return 0


def _cpu() -> str:
    from rfstudy.core.runtime import cpu_flags

    model = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), "?")
    isa = "AVX-512" if "avx512f" in cpu_flags() else "AVX2" if "avx2" in cpu_flags() else "SSE"
    return f"{model}, {isa}"


if __name__ == "__main__":
    sys.exit(main())
