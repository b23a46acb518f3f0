"""A new user's tour of bad inputs and faults, with counts (issue 11).

``python tests/robustness_tour.py [--jobs 4] [--skip-cli-faults]``

*Bad inputs*: each runs ``python -m rfstudy check|regenerate ...`` in a fresh process (some with
a bad ``RFSTUDY_*`` environment variable) and is *handled* when it exits non-zero with exactly one
stderr line ``error: ...`` that names the expected key, file, path, variable or notebook, is under
400 characters, and shows no traceback.

*Faults*: each damages or interrupts a run, then runs again; it *survived with nothing lost* when
the rerun ends with tables identical to a clean run's (wall-clock ``time_*`` columns aside) and
leaves no temporary file behind. Store faults run in this process on the ci profile (methods kf
and music); CLI faults run ``regenerate --profile ci --only 05`` with those two methods.

Prints one line per case and the two counts at the end; exits 1 when a case is not handled.
"""
from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

import pandas as pd  # noqa: E402

from rfstudy.study import runner, store

from rfstudy.study import keys

from rfstudy.core import safeio  # noqa: E402
from rfstudy.core.params import load  # noqa: E402
from test_robustness import children  # noqa: E402  (the process tree, one home)
from rfstudy.study.runner import ClosedLoop  # noqa: E402

METHODS = ["kf", "music"]
SMALL = ["--profile", "ci", "--only", "05", "--set", f"run.methods=[{', '.join(METHODS)}]",
         "--set", "run.extra_methods=[]", "-p", 'second_study=""']


def bomb(levels: int) -> str:
    items = ["&a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    items += [f"&a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, levels)]
    return "[" + ", ".join(items) + "]"


# Bad inputs ------------------------------------------------------------------------------------------
def bad_inputs(tmp: Path) -> list[tuple[str, list[str], str]]:
    """``(name, command line after 'python -m rfstudy', text the error must contain)``."""
    def file(name: str, content: str | bytes) -> str:
        path = tmp / name
        (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
        return str(path)

    def setting(name, value, expect=None, profile="ci"):
        return (f"--set {name}={value[:30]}", ["check", "--profile", profile, "--set", f"{name}={value}"],
                expect or name)

    cases = [
        setting("system.tx_power_dbm", ".nan"), setting("system.tx_power_dbm", ".inf"),
        setting("ddpm.guidance_weight", ".inf"), setting("ddpm.guidance_weight", "-.inf"),
        setting("system.carrier_hz", "1e999"), setting("system.noise_power_dbm", "1" + "0" * 400),
        setting("system.n_blocks", "1000000000"), setting("system.n_tx", "100000"),
        setting("system.n_rx", "100000"), setting("vae.hidden", "0"), setting("ddpm.hidden", "0"),
        setting("clutter.n_patches", "1000000000"), setting("ddpm.n_samples", "100000000"),
        setting("seeds", "[-1]"), setting("seeds", "[]"), setting("seeds", "[1.5]"),
        setting("seeds", f"[{2**40}]"), setting("system.n_slots", "0"), setting("system.n_slots", "-5"),
        setting("ddpm.n_steps", "0"), setting("cnn.kernel_size", "4"), setting("cnn.kernel_size", "0"),
        setting("doa.music_grid", "4"), setting("run.checkpoint_every", "0"),
        setting("run.keep_checkpoints", "0"), setting("run.torch_threads", "-1"),
        setting("ddpm.n_levels", "0"), setting("scene.q_values", "[0]"), setting("scene.q_values", "[100]"),
        setting("scene.n_targets", "0"), setting("system.n_beams", "0"), setting("system.codebook_size", "2"),
        setting("ddpm.tau_start", "0"), setting("ddpm.p_drop", "2"), setting("system.symbols", "bpsk"),
        setting("beams.policy", "best"), setting("run.methods", "[foo]"), setting("system.n_txx", "3"),
        setting("system", "3"), setting("system.n_tx", "abc"), setting("system.n_tx", "true"),
        setting("profile", "../../x"), setting("profile", "a/b"),
        setting("system.reflectivity_offset_db", "1000"), setting("vae.batch_size", "0"),
        setting("ddpm.buffer_size", "0"), setting("features.ema_rate", "0"), setting("metrics.gospa_p", "0"),
        setting("seeds", bomb(8), "seeds"),
        setting("ddpm.n_samples", "1000000", "ddpm.n_samples", profile="paper"),
        setting("system.n_blocks", "200000", "system.n_blocks", profile="paper"),
        setting("ddpm.hidden", "16384", "ddpm.hidden", profile="paper"),
        ("--set '{a: 1'", ["check", "--profile", "ci", "--set", "{a: 1"], "invalid YAML"),
        ("--set '{1: 2}'", ["check", "--profile", "ci", "--set", "{1: 2}"], "name must be text"),
        ("--set 'system.n_tx=[1'", ["check", "--profile", "ci", "--set", "system.n_tx=[1"], "system.n_tx"),
        ("--set noequals", ["check", "--profile", "ci", "--set", "noequals"], "key=value"),
        # issue 19: YAML semantics
        setting("seeds", "[0, 1, 0]", "values must be distinct"), setting("scene.q_values", "[3, 3]", "scene.q_values"),
        setting("run.methods", "[kf, kf]", "run.methods"), setting("run.workers", "100000", "run.workers"),
        setting("run.scheduler", "garbage", "run.scheduler"), setting("run.scheduler", "http://h:1", "run.scheduler"),
        ("--set '{system.n_tx: 3, system.n_tx: 4}'", ["check", "--profile", "ci", "--set", "{system.n_tx: 3, system.n_tx: 4}"],
         "key 'system.n_tx': written twice"),
    ]
    # issue 19: environment variables, checked before anything runs
    for name, value in (("RFSTUDY_BLAS_THREADS", "abc"), ("RFSTUDY_EXECUTOR", "unknown"),
                        ("RFSTUDY_MEMORY_BYTES", "1e999"), ("RFSTUDY_MEMORY_BYTES", "abc"),
                        ("RFSTUDY_MEMORY_BYTES", "-1"), ("RFSTUDY_SCHEDULER", "garbage"),
                        ("RFSTUDY_FORCE", "two words"), ("RFSTUDY_PROGRESS", "loud"), ("RFSTUDY_ARITHMETIC", "fast")):
        cases.append((f"{name}={value}", ["check", "--profile", "ci"], name, {name: value}))
    cases.append(("RFSTUDY_BLAS_THREADS=abc regenerate", ["regenerate", "--profile", "ci", "--out", str(tmp / "o"),
                                                          "--only", "01"], "RFSTUDY_BLAS_THREADS",
                  {"RFSTUDY_BLAS_THREADS": "abc"}))
    # issue 19: CLI selectors, checked before a cluster or a kernel starts
    regen = ["regenerate", "--profile", "ci", "--out", str(tmp / "o")]
    cases += [
        ("--only 09", regen + ["--only", "09"], "--only '09': no such notebook"),
        ("--only ''", regen + ["--only", ""], "--only '': empty"),
        ("-p undeclared", regen + ["--only", "05", "-p", "no_such_param=3"], "notebook 05_evaluation does not declare"),
        ("-p undeclared, all notebooks", regen + ["-p", "no_such_param=3"], "no selected notebook declares it"),
        ("-p smooth_blocks=abc", regen + ["--only", "05", "-p", "smooth_blocks=abc"],
         "-p smooth_blocks: notebook 05_evaluation takes an integer"),
        ("-p seed=-1", regen + ["--only", "01", "-p", "seed=-1"], "-p seed: notebook 01_system_model takes"),
        ("-p sample_sizes=[0]", regen + ["--only", "03", "-p", "sample_sizes=[0]"], "notebook 03_ddpm"),
        ("--scheduler garbage", regen + ["--scheduler", "garbage"], "--scheduler 'garbage'"),
    ]
    files = {
        "binary file": (b"\x89PNG\r\n\x1a\n\x00\xff\xfe", "not a UTF-8 text file"),
        "latin-1 file": ("profile: caf\xe9\n".encode("latin-1"), "not a UTF-8 text file"),
        "empty file": ("", "empty parameter file"),
        "comments only": ("# nothing\n", "empty parameter file"),
        "empty mapping": ("{}\n", "no parameters"),
        "a list": ("[1, 2]\n", "must be a YAML mapping"),
        "a scalar": ("hello\n", "must be a YAML mapping"),
        "alias bomb in seeds": (f"inherit: ci\nprofile: bomb\nseeds: {bomb(9)}\n", "aliases"),
        "recursive anchor": ("inherit: ci\nseeds: &a [*a]\n", "aliases"),
        "deep nesting": ("seeds: " + "[" * 5000 + "]" * 5000 + "\n", "nested too deeply"),
        "2 MiB file": ("# " + "x" * (2 << 20) + "\n", "not a parameter file"),
        "invalid YAML": ("a: b: c\n", "invalid YAML"),
        "tab indentation": ("system:\n\tn_tx: 3\n", "invalid YAML"),
        "profile is a path": ("inherit: ci\nprofile: ../../../tmp/x\n", "profile"),
        "profile is '..'": ("inherit: ci\nprofile: '..'\n", "profile"),
        "inherit unknown": ("inherit: no_such_profile\n", "no such parameter file"),
        "inherit a number": ("inherit: 3\n", "inherit"),
        "unknown nested key": ("inherit: ci\nsystem:\n  n_txx: 3\n", "system.n_txx"),
        "nan in a file": ("inherit: ci\nsystem:\n  tx_power_dbm: .nan\n", "system.tx_power_dbm"),
        "stem not a plain name": ("inherit: ci\n", "profile"),
        # issue 19
        "a leaf written twice": ("inherit: ci\nsystem:\n  n_tx: 8\n  n_tx: 9\n", "key 'system.n_tx': written twice"),
        "a section written twice": ("inherit: ci\nsystem:\n  n_tx: 8\nscene:\n  n_targets: 3\nsystem:\n  n_rx: 9\n",
                                    "key 'system': written twice"),
        "a 10^5-entry list": ("inherit: ci\nseeds: [" + ", ".join(map(str, range(100_000))) + "]\n",
                              "key 'seeds': a list of 100000 entries"),
    }
    for name, (content, expect) in files.items():
        fname = "bad name!.yaml" if name == "stem not a plain name" else name.replace(" ", "_") + ".yaml"
        cases.append((f"file: {name}", ["check", "--params", file(fname, content)], expect))
    cycle = tmp / "cycle.yaml"
    cycle.write_text(f"inherit: {cycle}\n")
    a_file = file("a_file", "x")
    cases += [
        ("file: inherits itself", ["check", "--params", str(cycle)], "inheritance cycle"),
        ("--params missing", ["check", "--params", str(tmp / "missing.yaml")], "no such parameter file"),
        ("--params a folder", ["check", "--params", str(tmp)], "no such parameter file"),
        ("--params /dev/zero", ["check", "--params", "/dev/zero"], "no such parameter file"),
        ("--profile no_such", ["check", "--profile", "no_such"], "no such parameter file"),
        ("--profile ../../etc/passwd", ["check", "--profile", "../../../../etc/passwd"], "passwd"),
        ("--out is a file", ["regenerate", "--profile", "ci", "--out", a_file], a_file),
        ("--out under a file", ["regenerate", "--profile", "ci", "--out", a_file + "/x"], a_file + "/x"),
        ("--out cannot be created", ["regenerate", "--profile", "ci", "--out", "/proc/no/such"], "/proc/no/such"),
        ("-p '{block: 1'", ["regenerate", "--profile", "ci", "--out", str(tmp / "o"), "-p", "{block: 1"],
         "invalid YAML"),
        ("-p 'a=[1'", ["regenerate", "--profile", "ci", "--out", str(tmp / "o"), "-p", "a=[1"], "invalid YAML"),
        ("-p profile=x", ["regenerate", "--profile", "ci", "--out", str(tmp / "o"), "-p", "profile=x"], "profile"),
        ("regenerate --set nan", ["regenerate", "--profile", "ci", "--out", str(tmp / "o"), "--set",
                                  "system.tx_power_dbm=.nan"], "system.tx_power_dbm"),
    ]
    return cases


def try_bad_input(case) -> tuple[str, bool, str]:
    name, args, expect, *env = case       # env: variables set for this case only
    res = subprocess.run([sys.executable, "-m", "rfstudy", *args], cwd=REPO, capture_output=True,
                         text=True, timeout=300, env=dict(os.environ, **env[0]) if env else None)
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    ok = (res.returncode != 0 and "Traceback" not in res.stderr and len(lines) == 1
          and lines[0].startswith("error: ") and len(lines[0]) < 400 and expect in lines[0])
    return name, ok, (lines[-1][:200] if lines else f"rc={res.returncode}, no message")


# Faults ----------------------------------------------------------------------------------------------
def numbers(t: pd.DataFrame) -> pd.DataFrame:
    return t.drop(columns=[c for c in t.columns if c.startswith("time_")]).reset_index(drop=True)


def same(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    try:
        pd.testing.assert_frame_equal(numbers(a), numbers(b), check_exact=True)
        return True
    except AssertionError:
        return False


def temps(root: Path) -> list[Path]:
    return [p for p in Path(root).rglob("*") if p.name.startswith(".tmp-") or p.name.endswith(".tmp")]


class Faults:
    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.p = load("ci", **{"run.methods": METHODS, "run.extra_methods": []})
        self.clean = runner.run_study(self.p, out=tmp / "clean", progress=False)
        self.devnull = open(os.devnull, "w")
        self.clean_runs: dict[str, pd.DataFrame] = {}

    def run(self, root, method="kf", make=ClosedLoop):
        return store.execute(make, params=self.p, method=method, n_targets=3, seed=0, root=root,
                             progress=False, stream=self.devnull)

    def ref(self, method="kf"):
        """The clean run's own table (the study table carries every method's columns)."""
        if method not in self.clean_runs:
            self.clean_runs[method] = self.run(self.tmp / "clean-runs", method)
        return self.clean_runs[method]

    def fresh(self, name):
        root = self.tmp / name
        self.run(root)
        return root, keys.run_dir(root, self.p, "kf", 3, 0)

    def ok(self, root, method="kf") -> bool:
        return same(self.run(root, method), self.ref(method)) and not temps(root)

    # each returns True when the rerun's table equals the clean run's ---------------------------
    def flipped_byte_readable(self):
        from test_robustness import readable_flip
        root, d = self.fresh("flip")
        (d / store.RESULT_NAME).write_bytes(readable_flip(d / store.RESULT_NAME))
        return self.ok(root)

    def truncated_result(self):
        root, d = self.fresh("trunc")
        raw = (d / store.RESULT_NAME).read_bytes()
        (d / store.RESULT_NAME).write_bytes(raw[: len(raw) // 2])
        return self.ok(root)

    def meta_deleted(self):
        root, d = self.fresh("nometa")
        (d / store.META_NAME).unlink()
        return self.ok(root)

    def meta_garbage(self):
        root, d = self.fresh("badmeta")
        (d / store.META_NAME).write_text("{not json")
        return self.ok(root)

    def result_swapped_with_another_run(self):
        root, d = self.fresh("swap")
        self.run(root, "music")
        other = keys.run_dir(root, self.p, "music", 3, 0)
        shutil.copy(other / store.RESULT_NAME, d / store.RESULT_NAME)
        return self.ok(root) and self.ok(root, "music")

    def killed(self, name: str, at_block: int) -> tuple[Path, Path]:
        """A kf run killed at ``at_block``: its results folder and run folder."""
        from loop_helpers import Killed, dying_loops
        root = self.tmp / name
        try:
            self.run(root, make=dying_loops(ClosedLoop, at_block))
        except Killed:
            pass
        return root, keys.run_dir(root, self.p, "kf", 3, 0)

    def killed_then_truncated_checkpoint(self):
        root, d = self.killed("killed", 19)
        newest = store.list_checkpoints(d)[0][1]
        newest.write_bytes(newest.read_bytes()[:100])
        return self.ok(root)

    def foreign_checkpoint(self):
        root, d = self.killed("foreign", 10)
        loop = ClosedLoop(self.p, "kf", 3, 0)
        for _ in range(16):
            loop.step()
        store.save_checkpoint(store.checkpoint_path(d, 16), loop.state_dict(), key="0" * 16, block=16)
        return self.ok(root)

    def stale_temps_everywhere(self):
        root, d = self.fresh("stale")
        (d / store.META_NAME).unlink()
        for folder in (d, root / "tables"):
            folder.mkdir(exist_ok=True)
            (folder / ".result.parquet.tmp").write_bytes(b"half")
            (folder / ".tmp-999999999-00000000-result.parquet").write_bytes(b"half")
        table = runner.run_study(self.p, out=root, progress=False)
        return same(table, self.clean) and not temps(root)

    def full_disk_during_result_write(self):
        root = self.tmp / "enospc"
        real = safeio.atomic_write

        def full(path, write, mode="wb"):
            if Path(path).name == store.RESULT_NAME:
                raise OSError(28, "No space left on device", str(path))
            return real(path, write, mode)
        safeio.atomic_write = full
        try:
            self.run(root)
            return False                           # the error must surface
        except OSError:
            pass
        finally:
            safeio.atomic_write = real
        return self.ok(root)

    def stale_lock_file(self):
        root, d = self.fresh("lock")
        (d / store.META_NAME).unlink()
        (d / store.LOCK_NAME).write_text("999999999")          # a holder that died
        return self.ok(root)

    def sigkill_worker_mid_run(self):
        root = self.tmp / "sigkill"
        worker = [sys.executable, str(REPO / "tests" / "store_worker.py"), str(root), "kf", "--delay", "0.1",
                  "--set", f"run.methods=[{', '.join(METHODS)}]", "--set", "run.extra_methods=[]"]
        proc = subprocess.Popen(worker, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        d = Path(proc.stdout.readline().strip().removeprefix("run_dir="))
        while not store.list_checkpoints(d) and proc.poll() is None:
            time.sleep(0.02)
        proc.kill()
        proc.wait()
        return self.ok(root)

    def two_workers_one_run(self):
        root = self.tmp / "two"
        worker = [sys.executable, str(REPO / "tests" / "store_worker.py"), str(root), "kf", "--delay", "0.05",
                  "--set", f"run.methods=[{', '.join(METHODS)}]", "--set", "run.extra_methods=[]"]
        procs = [subprocess.Popen(worker, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                 for _ in range(2)]
        codes = [p.wait() for p in procs]
        return codes == [0, 0] and self.ok(root)

    # issue 19: files that are self-consistent but wrong, a symlinked run folder ------------------
    def rewritten_checkpoint(self, name, change) -> bool:
        """A kf run killed at block 19 whose newest checkpoint is rewritten with ``change`` (its
        checksum matches): the rerun sets it aside and equals the clean run."""
        root, d = self.killed(name, 19)
        key = keys.run_key(self.p, "kf", 3, 0)
        block, path = store.list_checkpoints(d)[0]
        b, state, elapsed = store.load_checkpoint(path, key=key, with_elapsed=True)
        change(state)
        store.save_checkpoint(path, state, key=key, block=b, elapsed_s=elapsed)
        return self.ok(root) and len(list(d.glob(f"{path.name}{store.BAD_SUFFIX}*"))) == 1

    def checkpoint_wrong_shapes(self):
        return self.rewritten_checkpoint("ckshape", lambda s: s["scene"].update(pos=s["scene"]["pos"][:2]))

    def checkpoint_wrong_shape_seen_in_its_first_block(self):
        return self.rewritten_checkpoint("ckfirst", lambda s: s["tracker"].update(x=s["tracker"]["x"][:2]))

    def result_wrong_schema_matching_checksum(self):
        root, d = self.fresh("schema")
        wrong = pd.read_parquet(d / store.RESULT_NAME).drop(columns=["phase"])
        meta = store.read_meta(d)
        meta.update(result_sha256=store._write_result(d / store.RESULT_NAME, wrong), n_rows=len(wrong))
        (d / store.META_NAME).write_text(json.dumps(meta))
        table = runner.run_study(self.p, out=root, progress=False, executor="sequential")
        return (same(table, self.clean) and not temps(root)
                and len(list(d.glob(f"{store.RESULT_NAME}{store.BAD_SUFFIX}*"))) == 1)

    def folder_instead_of(self, name: str) -> bool:
        root, d = self.fresh(f"folder-{name}")
        (d / name).unlink()
        (d / name).mkdir()
        return self.ok(root) and len(list(d.glob(f"{name}{store.BAD_SUFFIX}*"))) == 1

    def meta_is_a_folder(self):
        return self.folder_instead_of(store.META_NAME)

    def lock_is_a_folder(self):
        return self.folder_instead_of(store.LOCK_NAME)

    def result_is_a_folder(self):
        return self.folder_instead_of(store.RESULT_NAME)

    def run_folder_is_a_symlink(self):
        """Refused (one line naming the folder) and nothing written outside; once the link is
        removed the run equals the clean one."""
        root, outside = self.tmp / "symlink", self.tmp / "outside"
        outside.mkdir()
        d = keys.run_dir(root, self.p, "kf", 3, 0)
        d.parent.mkdir(parents=True)
        d.symlink_to(outside, target_is_directory=True)
        try:
            self.run(root)
            return False
        except store.StoreError as exc:
            if "\n" in str(exc) or str(d) not in str(exc) or list(outside.iterdir()):
                return False
        d.unlink()
        return self.ok(root)

    # CLI faults ---------------------------------------------------------------------------------
    def regenerate(self, out, *extra) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", "rfstudy", "regenerate", "--out", str(out), *SMALL, *extra],
                                cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))

    def cli_tables_ok(self, out) -> bool:
        t = pd.read_parquet(out / "tables" / "closed_loop.parquet")
        summary = runner.summarise(self.clean)
        csv = pd.read_csv(out / "tables" / "inference_averages.csv")
        return (same(t, self.clean) and csv.equals(pd.read_csv(io.StringIO(summary.to_csv(index=False))))
                and not temps(out))

    def cli_signal(self, sig, *extra):
        out = self.tmp / f"cli-{sig}{'-jobs' if extra else ''}"
        proc = self.regenerate(out, *extra)
        while not list((out / "runs").glob("*/run.log")) and proc.poll() is None:
            time.sleep(0.05)
        proc.send_signal(sig)
        _, err = proc.communicate()
        if "Traceback" in err or list((out / "notebooks").glob(".tmp-*")) and sig != signal.SIGKILL:
            return False
        again = self.regenerate(out)
        again.communicate()
        return again.returncode == 0 and self.cli_tables_ok(out)

    def cli_sigint(self):
        return self.cli_signal(signal.SIGINT)

    def cli_sigterm(self):
        return self.cli_signal(signal.SIGTERM)

    def cli_sigkill(self):
        return self.cli_signal(signal.SIGKILL)

    def cli_sighup(self):
        return self.cli_signal(signal.SIGHUP)

    def cli_dead_kernel(self):
        """The notebook kernel killed (SIGKILL) inside its runs: one line naming the notebook,
        exit 1; the next call completes."""
        out = self.tmp / "cli-dead-kernel"
        proc = self.regenerate(out)
        while not list((out / "runs").glob("*/run.log")) and proc.poll() is None:
            time.sleep(0.05)
        kernels = [pid for pid in children(proc.pid) if b"ipykernel" in _cmdline(pid)]
        if len(kernels) != 1:
            proc.kill()
            proc.wait()
            return False
        os.kill(kernels[0], signal.SIGKILL)
        _, err = proc.communicate()
        lines = [ln for ln in err.splitlines() if ln.strip()]
        if (proc.returncode != 1 or len(lines) != 1
                or not lines[0].startswith("error: notebook 05_evaluation: kernel died")):
            return False
        again = self.regenerate(out)
        again.communicate()
        return again.returncode == 0 and self.cli_tables_ok(out)

    def cli_sigterm_notebook_jobs(self):
        """SIGTERM to ``regenerate --notebook-jobs 2`` (05 and 01b in child processes): the children
        stop their kernels, nothing half-written is left, the next call completes."""
        return self.cli_signal(signal.SIGTERM, "--only", "01b", "--notebook-jobs", "2")

    def cli_two_at_once(self):
        out = self.tmp / "cli-two"
        procs = [self.regenerate(out), self.regenerate(out)]
        codes = [p.wait() for p in procs]
        return codes == [0, 0] and self.cli_tables_ok(out)


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


STORE_FAULTS = ["flipped_byte_readable", "truncated_result", "meta_deleted", "meta_garbage",
                "result_swapped_with_another_run", "killed_then_truncated_checkpoint", "foreign_checkpoint",
                "stale_temps_everywhere", "full_disk_during_result_write", "stale_lock_file",
                "sigkill_worker_mid_run", "two_workers_one_run",
                "checkpoint_wrong_shapes", "checkpoint_wrong_shape_seen_in_its_first_block",
                "result_wrong_schema_matching_checksum", "meta_is_a_folder", "lock_is_a_folder",
                "result_is_a_folder", "run_folder_is_a_symlink"]
CLI_FAULTS = ["cli_sigint", "cli_sigterm", "cli_sigkill", "cli_two_at_once", "cli_sigterm_notebook_jobs",
              "cli_sighup", "cli_dead_kernel"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=4, help="bad inputs tried in parallel")
    ap.add_argument("--skip-cli-faults", action="store_true")
    ap.add_argument("--fault", action="append", default=[], metavar="NAME",
                    help="try only these faults (and every bad input); names as printed")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="rfstudy-tour-") as tmp:
        tmp = Path(tmp)
        cases = bad_inputs(tmp)
        with ThreadPoolExecutor(a.jobs) as pool:
            results = list(pool.map(try_bad_input, cases))
        for name, ok, line in results:
            print(f"  bad input {'handled' if ok else 'NOT HANDLED'}: {name}: {line}")
        handled = sum(ok for _, ok, _ in results)
        faults = Faults(tmp / "faults")
        survived = []
        names = STORE_FAULTS + ([] if a.skip_cli_faults else CLI_FAULTS)
        for name in [n for n in names if not a.fault or n in a.fault]:
            t0 = time.perf_counter()
            try:
                ok = bool(getattr(faults, name)())
            except Exception as exc:   # noqa: BLE001 (a fault the tour reports)
                ok = False
                name += f" ({type(exc).__name__}: {str(exc)[:100]})"
            survived.append(ok)
            print(f"  fault {'survived' if ok else 'LOST'}: {name} ({time.perf_counter() - t0:.1f} s)",
                  flush=True)
    print(f"bad inputs: {len(results)} tried, {handled} handled")
    print(f"faults: {len(survived)} tried, {sum(survived)} survived with nothing lost")
    return 0 if handled == len(results) and all(survived) else 1


if __name__ == "__main__":
    raise SystemExit(main())
