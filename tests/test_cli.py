"""`python -m rfstudy regenerate`: executes the listed notebooks with papermill into --out."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from rfstudy.study.notebooks import NOTEBOOKS

REPO = Path(__file__).resolve().parent.parent


def run_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "rfstudy", *args], capture_output=True, text=True,
                          cwd=REPO, timeout=timeout)


def test_regenerate_one_notebook_with_an_override_and_a_notebook_parameter(tmp_path):
    nb = next(n for n in NOTEBOOKS if n.name.startswith("01b"))
    res = run_cli("regenerate", "--profile", "ci", "--out", str(tmp_path), "--only", "01b",
                  "--set", "system.reflectivity_offset_db=40", "-p", "offset_db=40.0")
    assert res.returncode == 0, res.stderr[-2000:]
    executed = tmp_path / "notebooks" / f"{nb.name}.ipynb"
    assert executed.is_file()
    for stem in nb.figures:
        assert (tmp_path / "figures" / f"{stem}.png").is_file() and (tmp_path / "figures" / f"{stem}.pdf").is_file()
    injected = [c for c in json.loads(executed.read_text())["cells"]
                if "injected-parameters" in c.get("metadata", {}).get("tags", [])]
    src = "".join(injected[0]["source"])
    assert "system.reflectivity_offset_db=40" in src and 'profile = "ci"' in src
    assert "offset_db = 40.0" in src
    # the kernel talks over IPC sockets: no TCP port, and no ipykernel warning about one
    assert "without encryption" not in res.stderr and "[IPKernelApp] WARNING" not in res.stderr, res.stderr[-2000:]
    assert not list((tmp_path / "notebooks").glob(".tmp-*")), "temporary notebook left behind"


def test_notebooks_command_lists_the_ordered_list():
    res = run_cli("notebooks", timeout=60)
    assert res.returncode == 0
    assert res.stdout.split() == [nb.name for nb in NOTEBOOKS]


def test_notebook_jobs_run_notebooks_side_by_side_on_one_cluster(tmp_path):
    """--notebook-jobs 2: two notebooks in child processes at once; both executed, their figures
    written, a notebook parameter handed only to the notebook that declares it."""
    names = [n.name for n in NOTEBOOKS if n.name.startswith(("01_", "01b"))]
    res = run_cli("regenerate", "--profile", "ci", "--out", str(tmp_path), "--notebook-jobs", "2",
                  "--only", names[0], "--only", names[1], "-p", "block=0")
    assert res.returncode == 0, res.stderr[-2000:]
    assert "2 notebooks, up to 2 at once" in res.stdout
    for name in names:
        assert (tmp_path / "notebooks" / f"{name}.ipynb").is_file()
        assert f"regenerate: {name} done" in res.stdout
    for nb in NOTEBOOKS:
        if nb.name in names:
            assert all((tmp_path / "figures" / f"{stem}.png").is_file() for stem in nb.figures)
    injected = {name: "".join(next(c for c in json.loads((tmp_path / "notebooks" / f"{name}.ipynb").read_text())["cells"]
                                   if "injected-parameters" in c.get("metadata", {}).get("tags", []))["source"])
                for name in names}
    assert "block = 0" in injected[names[1]] and "block = " not in injected[names[0]], injected
    bad = run_cli("regenerate", "--profile", "ci", "--out", str(tmp_path), "--notebook-jobs", "0", timeout=60)
    assert bad.returncode == 2 and "--notebook-jobs 0" in bad.stderr and "Traceback" not in bad.stderr


def test_the_console_command_has_a_version_and_help_with_defaults():
    import tomllib

    exe = Path(sys.executable).parent / "rfstudy"      # [project.scripts], installed by make env
    assert exe.is_file(), "the console command rfstudy is not installed in this environment"
    version = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    res = subprocess.run([str(exe), "--version"], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == f"rfstudy {version}"
    res = subprocess.run([str(exe), "check", "--profile", "ci"], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert res.returncode == 0 and "ok (profile ci" in res.stdout, res.stderr
    helps = run_cli("regenerate", "--help", timeout=60).stdout
    assert "(default: quick)" in " ".join(helps.split()) and "usage: rfstudy regenerate" in helps
    assert ":mod:" not in run_cli("--help", timeout=60).stdout   # no reStructuredText in the help


def test_runs_lists_the_store_and_prunes_what_is_asked_but_not_a_run_in_use(tmp_path):
    import fcntl
    import os

    from rfstudy.core.params import load
    from rfstudy.study.runner import run_study

    p = load("ci")
    run_study(p, methods=["kf"], q_values=[3], seeds=[0], out=tmp_path, executor="sequential", progress=False)
    runs = tmp_path / "runs"
    finished = [d.name for d in runs.iterdir()]
    (runs / "kf-Q3-s1-0123456789abcdef").mkdir()                        # empty
    (runs / "kf-Q3-s2-0123456789abcdef").mkdir()
    (runs / "kf-Q3-s2-0123456789abcdef" / "ckpt-8.pt").write_bytes(b"x")  # partial
    busy = runs / "kf-Q3-s3-0123456789abcdef"
    busy.mkdir()                                                          # empty, but a process holds it
    fd = os.open(busy / "lock", os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        res = run_cli("runs", "--results", str(tmp_path), timeout=120)
        assert res.returncode == 0, res.stderr
        assert "4 run(s), 2 empty, 1 finished, 1 partial" in res.stdout
        res = run_cli("runs", "--results", str(tmp_path), "--prune", "partial", "--prune", "empty", timeout=120)
        assert res.returncode == 0 and "removed 2 run(s); 1 in use, kept: kf-Q3-s3" in res.stdout, res.stdout
    finally:
        os.close(fd)
    assert sorted(d.name for d in runs.iterdir()) == sorted(finished + [busy.name])
    res = run_cli("runs", "--results", str(tmp_path / "nothing"), timeout=60)
    assert res.returncode == 2 and res.stderr.startswith("error:") and "Traceback" not in res.stderr


def test_make_env_registers_the_named_kernel_of_this_environment():
    res = subprocess.run([sys.executable, "-m", "jupyter", "kernelspec", "list", "--json"], capture_output=True,
                         text=True, timeout=60)
    specs = json.loads(res.stdout)["kernelspecs"]
    assert "rfstudy" in specs, "make env registers the kernel 'rfstudy' (Makefile)"
    spec = specs["rfstudy"]["spec"]
    assert spec["display_name"] == "Python (rfstudy)"
    assert Path(spec["argv"][0]).resolve() == Path(sys.executable).resolve()


def test_an_override_run_writes_its_own_folder_and_leaves_the_default_results_untouched(tmp_path):
    import hashlib
    import os
    import shutil

    import yaml

    from rfstudy.core.params import load

    src = tmp_path / "src"                      # a copy of the study, so its results/ is the test's own
    for part in ("rfstudy", "params", "notebooks"):
        shutil.copytree(REPO / part, src / part, ignore=shutil.ignore_patterns("__pycache__"))
    env = {**os.environ, "PYTHONPATH": str(src)}

    def regen(*extra):
        res = subprocess.run([sys.executable, "-m", "rfstudy", "regenerate", "--profile", "ci", "--only", "01b", *extra],
                             capture_output=True, text=True, cwd=src, env=env, timeout=300)
        assert res.returncode == 0, res.stderr[-2000:]
        return res

    def snapshot(folder):
        return {p.relative_to(folder): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted(folder.rglob("*")) if p.is_file()}

    regen()
    default = src / "results" / "ci"
    before = snapshot(default)
    assert before and not (default / "params.yaml").exists()
    res = regen("--set", "system.reflectivity_offset_db=40")
    override = load("ci", **{"system.reflectivity_offset_db": 40.0})
    folder = src / "results" / f"ci-{override.digest()[:8]}"
    assert f"-> {folder}" in res.stdout
    assert (folder / "tables").is_dir() and any((folder / "figures").glob("*.png"))
    assert snapshot(default) == before                               # the default results: untouched
    record = yaml.safe_load((folder / "params.yaml").read_text())
    assert record["system"]["reflectivity_offset_db"] == 40.0
    assert load(folder / "params.yaml").digest() == override.digest()   # the record reloads as the run's parameters
