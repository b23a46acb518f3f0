"""A plain ``pip install .`` (not editable) is a working study: the console command finds the
profiles that travel with the package (setup.py copies params/ into rfstudy/profiles)."""
from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_pip_install_into_a_fresh_environment_runs_check(tmp_path):
    import time

    start = time.time()
    env_dir = tmp_path / "env"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    # the dependencies are this environment's (no download): visible through a path entry, after the new
    # environment's own site-packages, so the installed rfstudy is found before any other
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    # the bundled setuptools of Python 3.11's venv predates the built-in bdist_wheel: build with this one's
    subprocess.run([py, "-m", "pip", "uninstall", "-q", "-y", "setuptools"], capture_output=True, check=True, timeout=120)
    # build from a copy of the tracked files, so the checkout gets no build/ or egg-info of its own
    src = tmp_path / "src"
    listed = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z"], capture_output=True, text=True)
    files = [f for f in listed.stdout.split("\0") if f] if listed.returncode == 0 else []
    if files:
        for f in files:
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            if (ROOT / f).is_file():
                shutil.copy2(ROOT / f, src / f)
    else:                                          # not a git checkout: the tree without what is built
        shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", "results", "build", "*.egg-info", ".git"))
    build = subprocess.run([py, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-index",
                            str(src)], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert build.returncode == 0, build.stderr[-2000:]
    installed = site / "rfstudy"
    assert (installed / "profiles" / "paper.yaml").is_file() and not (installed / "profiles").is_symlink()
    where = subprocess.run([py, "-c", "import rfstudy, rfstudy.core.params as p; print(rfstudy.__file__); print(p.PARAMS_DIR)"],
                           capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert str(installed) in where.stdout and str(ROOT) not in where.stdout, where.stdout + where.stderr
    assert not (ROOT / "build").exists() or (ROOT / "build").stat().st_mtime < start   # the checkout untouched
    out = subprocess.run([env_dir / "bin" / "rfstudy", "check", "--profile", "ci"], capture_output=True, text=True,
                         cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "ci" in out.stdout
    bad = subprocess.run([env_dir / "bin" / "rfstudy", "check", "--profile", "nope"], capture_output=True, text=True,
                         cwd=tmp_path, timeout=300)
    assert bad.returncode != 0 and "Traceback" not in bad.stderr and "ci" in bad.stderr + bad.stdout   # names the known ones
