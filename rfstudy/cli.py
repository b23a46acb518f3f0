"""Command line: ``python -m rfstudy regenerate | check``.

``regenerate --profile NAME [--params FILE] [--out DIR] [--set KEY=VALUE ...] [--scheduler ADDRESS] [--notebook-jobs N]``
executes every notebook of :data:`rfstudy.study.notebooks.NOTEBOOKS` in order with papermill and writes
the executed notebooks, tables and figures under DIR (default ``results/NAME/``). With the Dask
executor (``run.executor``, the default) it starts one LocalCluster (or uses ``--scheduler``) and
hands its address to every notebook kernel in ``RFSTUDY_SCHEDULER`` (see rfstudy.study.executor). Bad parameters give a
one-line message and exit status 2, with no traceback; a failing notebook exits 1, and so does a
file system error (a full disk, a folder that cannot be written: one line naming the path).

``--notebook-jobs N`` executes up to N notebooks at once, each in a child ``regenerate --only``
process on the same cluster (the notebooks do not read each other's outputs). Each notebook
submits all of its closed-loop runs before it waits for the first
(:func:`rfstudy.study.runner.submit_studies`), so with N >= 4 every run of a profile can be in flight at
once and on a large cluster the wall time tends to the longest run's, not the sum of one longest
run per notebook batch (``python -m rfstudy.bench study`` projects both).

SIGINT, SIGTERM and SIGHUP (a closed terminal or ssh session) stop the notebook kernel first (it
runs in its own session, so it would not see a Ctrl-C), remove the temporary executed notebook and
exit 130 / 143 / 129; the kernel is also started with ``PR_SET_PDEATHSIG`` (Linux), so even a
SIGKILL of the command takes it along. Closed-loop runs interrupted this way resume from their
checkpoints on the next call. A kernel that dies (killed, out of memory) ends the command with one
line naming the notebook and exit status 1.

Before anything runs, the command checks every ``RFSTUDY_*`` environment variable
(:mod:`rfstudy.core.envvars`), the profile, the ``--only`` selectors (a notebook's number or name:
``--only 01`` is ``01_system_model`` only) and every ``-p`` parameter against the parameters cell
of each selected notebook (a name no selected notebook declares, a value of another type or out
of the range the cell states: :func:`rfstudy.study.notebooks.notebook_parameters`).

*Length.* The command line and the notebook kernels it owns are one module: the signal handling
that stops a kernel must see every kernel the commands start.

Notebook kernels talk to this process over IPC sockets (Unix domain sockets in a private temporary
folder), not TCP: nothing listens on the network, and ipykernel has no unencrypted TCP to warn
about.
"""
from __future__ import annotations

import argparse
import errno
import os
import signal
import sys
import time
from pathlib import Path

from rfstudy.study import executor as ex
from rfstudy.study import notebooks as nbs
from rfstudy.core import safeio
from rfstudy.core.params import (ParamsError, load, output_folder, parse_overrides, results_folder, scheduler_problem,
                                 short)

REPO = Path(__file__).resolve().parent.parent
_DESCRIPTION = ("The rfstudy notebooks, run headless: regenerate every table and figure of a profile, "
                "check a profile, write the findings document, list the notebooks (also: python -m rfstudy).")


class _Help(argparse.HelpFormatter):
    """Help that shows an option's default where it has one and its text does not say it."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.default not in (None, "", [], False, argparse.SUPPRESS) and "default" not in text:
            text += " (default: %(default)s)"
        return text


def _version() -> str:
    """The installed distribution's version (pyproject.toml's, for an editable install too)."""
    from importlib import metadata

    try:
        return metadata.version("rfstudy")
    except metadata.PackageNotFoundError:   # run from a source tree that was never installed
        return "0+unknown"


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="rfstudy", description=_DESCRIPTION, formatter_class=_Help)
    ap.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = ap.add_subparsers(dest="command", required=True,
                            parser_class=lambda **kw: argparse.ArgumentParser(formatter_class=_Help, **kw))

    def common(p):
        p.add_argument("--profile", default="quick", help="profile in params/ (ci | quick | paper)")
        p.add_argument("--params", default="", help="a YAML profile file; overrides --profile")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override one parameter, e.g. --set system.reflectivity_offset_db=40")

    rg = sub.add_parser("regenerate", help="execute every notebook and regenerate every figure")
    common(rg)
    rg.add_argument("--out", default="", help="results folder (default results/<profile>/)")
    rg.add_argument("--only", action="append", default=[],
                    help="run only these notebooks: a number (01, 01b, 05) or a name (05_evaluation)")
    rg.add_argument("--force", action="store_true", help="recompute closed-loop runs even if cached")
    rg.add_argument("--executor", choices=("dask", "sequential"), default="",
                    help="where the closed-loop runs execute (default run.executor: dask)")
    rg.add_argument("--scheduler", default="", metavar="ADDRESS",
                    help="a running Dask scheduler (tcp://host:8786) for the runs, instead of a LocalCluster "
                         "of run.workers single-threaded processes started here for every notebook")
    rg.add_argument("-p", "--notebook-param", action="append", default=[], metavar="NAME=VALUE",
                    help="set a notebook's own parameter (e.g. -p smooth_blocks=5) in every notebook that "
                         "declares it; see papermill --help-notebook notebooks/NN.ipynb")
    rg.add_argument("--notebook-jobs", type=int, default=1, metavar="N",
                    help="execute up to N notebooks at once, each in its own process on the one cluster "
                         "(the notebooks are independent; their closed-loop runs then share the workers, so "
                         "none waits behind another notebook's). Default 1: one after another, in order")
    ck = sub.add_parser("check", help="validate a profile and print its parameter hash")
    common(ck)
    sub.add_parser("notebooks", help="list the ordered notebooks")
    rn = sub.add_parser("runs", help="list the closed-loop runs of a results folder's store, and prune them")
    rn.add_argument("--profile", default="quick", help="profile whose results folder to read (results/<profile>/)")
    rn.add_argument("--results", default="", help="a results folder instead (its runs/ subfolder)")
    rn.add_argument("--prune", action="append", default=[], choices=("partial", "empty", "finished"),
                    help="remove the runs of this status (partial: checkpoints only; a run in use is kept)")
    rn.add_argument("--prune-method", action="append", default=[], metavar="METHOD",
                    help="remove every run of this method (e.g. after changing it)")
    cp = sub.add_parser("compare", help="run labelled configurations (a method with overrides) on the same scenes "
                                        "and compare them, paired by seed, with the echo-free references")
    common(cp)
    cp.add_argument("--config", action="append", default=[], metavar="LABEL=METHOD[:OVERRIDES]",
                    help="a configuration, e.g. --config mc=music_clutter or "
                         "--config 'gnn=stonesoup_gnn:{stonesoup.detector: music, doa.clutter_suppression: monostatic}'")
    cp.add_argument("--seeds", default="", help="seeds, e.g. 0-4 or 100,101 (default: the profile's)")
    cp.add_argument("--q", type=int, default=0, help="number of targets Q (default scene.n_targets)")
    cp.add_argument("--against", default="grid,train-mean",
                    help="labels every other is paired with (references or configurations)")
    cp.add_argument("--write", default="", metavar="FILE.csv", help="also write the per-seed table here")
    rp = sub.add_parser("report", help="write a document whose numbers come from a results folder "
                                       "(default: docs/findings.template.md -> results/<profile>/findings.md)")
    common(rp)
    rp.add_argument("--results", default="", help="results folder (default results/<profile>/)")
    rp.add_argument("--template", default="", help="a Markdown template (default docs/findings.template.md)")
    rp.add_argument("--write", default="", metavar="FILE",
                    help="where to write it (default <results>/findings.md; docs/findings.md is the ci one)")
    return ap


def _compare(args) -> int:
    """``rfstudy compare``: the configurations on the seeds, then the paired summary as Markdown."""
    from rfstudy import trackers
    from rfstudy.study import compare

    p = load(args.params or args.profile, **parse_overrides(_overrides(args.set)))
    if not args.config:
        raise CommandError("--config: give at least one configuration (LABEL=METHOD[:OVERRIDES])")
    try:
        configs = dict(compare.parse_config(c, parse_overrides) for c in args.config)
        if len(configs) != len(args.config):
            raise ValueError("--config: every label must be distinct")
        seeds = compare.seed_list(args.seeds) if args.seeds else list(p.seeds)
        against = [a.strip() for a in args.against.split(",") if a.strip()]
        for label, (method, overrides) in configs.items():   # every configuration valid before any run
            try:
                p.with_overrides(**overrides)
                trackers.tracker_class(method)
            except (ParamsError, ValueError) as exc:
                raise CommandError(f"--config {label}: {exc}") from None
        table = compare.run_configs(p, configs, seeds, args.q or None, progress=lambda m: print(f"  {m}", flush=True))
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if args.write:
        safeio.write_text(Path(args.write), table.to_csv(index=False))
    print(f"compare: profile {p.profile}, hash {p.digest()}, seeds {seeds}; {compare.METRICS[0]} (inference means)")
    print(compare.markdown(compare.summarise(table, against), against), flush=True)
    return 0


def _runs(args) -> int:
    """``rfstudy runs``: the store's inventory (one line per run, then the totals), then the pruning asked for."""
    from rfstudy.study import store

    root = Path(args.results) if args.results else REPO / "results" / args.profile
    if not (root / "runs").is_dir():
        raise CommandError(f"{root}: no runs/ folder (nothing has run into this results folder)")
    inv = store.inventory(root)
    if len(inv):
        show = inv.assign(MiB=(inv["bytes"] / 2 ** 20).round(2), compute_s=inv["compute_s"].round(1))
        print(show[["run", "status", "newest_checkpoint", "compute_s", "MiB"]].to_string(index=False))
    counts = inv["status"].value_counts().to_dict()
    print(f"{root / 'runs'}: {len(inv)} run(s), {', '.join(f'{v} {k}' for k, v in sorted(counts.items())) or 'none'}, "
          f"{inv['bytes'].sum() / 2 ** 20:.1f} MiB", flush=True)
    if args.prune or args.prune_method:
        removed, busy = store.prune(root, statuses=args.prune, methods=args.prune_method)
        print(f"removed {len(removed)} run(s)" + (f"; {len(busy)} in use, kept: {', '.join(busy)}" if busy else ""))
    return 0


def _overrides(sets: list[str]) -> str:
    return "; ".join(sets)


class CommandError(Exception):
    """A bad command line that is not a parameter (e.g. an --out that cannot be a folder)."""


# The notebook kernel: started in its own session by jupyter_client, so a Ctrl-C or a SIGTERM
# to this process would not reach it. Every kernel this process starts is recorded here and
# killed (its whole process group) before the command exits on a signal.
_KERNELS: list = []
_SIGNALLED: list[int] = []
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
RESERVED = ("profile", "params_file", "overrides", "out_dir")   # notebook parameters regenerate sets
# The kernels' IPC sockets: one private folder per process (removed by _remove_ipc_dir). A Unix
# socket path has at most 107 bytes, so a temporary folder with a longer name falls back to TCP.
_IPC: dict = {}


def _die_with_parent(parent: int):
    """A Popen preexec_fn: the child gets SIGKILL when this process dies (Linux prctl)."""
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None

    def preexec() -> None:
        prctl(1, signal.SIGKILL, 0, 0, 0)   # PR_SET_PDEATHSIG
        if os.getppid() != parent:          # the parent died before the prctl
            os._exit(1)
    return preexec


def _ipc_base() -> str | None:
    """A fresh socket name prefix in this process's private IPC folder, or None (use TCP)."""
    import itertools
    import tempfile

    if "dir" not in _IPC:
        if len(tempfile.gettempdir()) > 60:
            return None
        _IPC["dir"] = tempfile.mkdtemp(prefix="rfstudy-kernels-")   # mode 0700: this user only
        _IPC["n"] = itertools.count()
    return os.path.join(_IPC["dir"], f"k{next(_IPC['n'])}")


def _remove_ipc_dir() -> None:
    import shutil

    d = _IPC.pop("dir", None)
    _IPC.clear()
    if d:
        shutil.rmtree(d, ignore_errors=True)


def _kernel_manager_class():
    from jupyter_client import AsyncKernelManager
    from traitlets import default

    class TrackedKernelManager(AsyncKernelManager):
        """A kernel over IPC sockets (no TCP port: ipykernel's "running over TCP without
        encryption" warning does not apply), recorded in _KERNELS, dying with this process."""

        @default("transport")
        def _rfstudy_transport(self):
            base = _ipc_base()
            if base is None:
                return "tcp"
            self._rfstudy_ipc_base = base
            return "ipc"

        @default("ip")
        def _rfstudy_ip(self):
            if self.transport == "ipc":
                return getattr(self, "_rfstudy_ipc_base", None) or _ipc_base() or "127.0.0.1"
            return "127.0.0.1"

        async def _async_launch_kernel(self, kernel_cmd, **kw):
            preexec = _die_with_parent(os.getpid())
            if preexec is not None:
                kw.setdefault("preexec_fn", preexec)
            await super()._async_launch_kernel(kernel_cmd, **kw)
            _KERNELS.append(self)
    return TrackedKernelManager


def _kill_kernels() -> None:
    """SIGKILL every kernel this process started (process group: the kernel leads its session)
    and wait for it, so an immediate restart cannot overlap it."""
    while _KERNELS:
        km = _KERNELS.pop()
        proc = getattr(getattr(km, "provisioner", None), "process", None)
        if proc is None or proc.poll() is not None:
            continue
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except OSError:
            try:
                proc.kill()
            except OSError:
                pass
        try:
            proc.wait(timeout=10)
        except Exception:
            pass
        for cleanup in (km.cleanup_connection_file, km.cleanup_ipc_files):
            try:
                cleanup()
            except Exception:
                pass


def _kernel_death(km) -> str:
    """How the kernel of ``km`` ended, for the one-line message of a dead kernel."""
    proc = getattr(getattr(km, "provisioner", None), "process", None)
    code = proc.poll() if proc is not None else None
    if code is None:
        return "kernel died"
    if code < 0:
        name = signal.Signals(-code).name if -code in signal.valid_signals() else f"signal {-code}"
        hint = " (out of memory, or killed by hand)" if -code == signal.SIGKILL else ""
        return f"kernel died: killed by {name}{hint}"
    return f"kernel died: exit status {code}"


class _QuietDeadKernel:
    """A filter for papermill's logger: nbclient logs "Kernel died while waiting for execute
    reply." before it raises DeadKernelError, which regenerate reports in one line itself."""

    @staticmethod
    def filter(record) -> bool:
        return not str(record.getMessage()).startswith("Kernel died")


def _on_signal(signum, frame):
    _SIGNALLED.append(signum)
    _kill_kernels()
    raise KeyboardInterrupt


def _results_folder(out: Path) -> None:
    """Create ``out/notebooks`` or say in one line why ``out`` cannot be the results folder."""
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {out}: exists and is not a folder")
    try:
        (out / "notebooks").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandError(f"--out {out}: cannot create the results folder "
                           f"({exc.strerror or exc}{': ' + str(exc.filename) if exc.filename else ''})") from None
    if not os.access(out / "notebooks", os.W_OK | os.X_OK):
        raise CommandError(f"--out {out}: the results folder is not writable")


def regenerate(args) -> int:
    import papermill as pm

    if args.notebook_jobs < 1:
        raise CommandError(f"--notebook-jobs {args.notebook_jobs}: must be at least 1")
    if args.scheduler and scheduler_problem(args.scheduler):
        raise CommandError(f"--scheduler {short(args.scheduler)}: {scheduler_problem(args.scheduler)}")
    overrides = _overrides(args.set)
    params = load(args.params or args.profile, **parse_overrides(overrides))
    out = Path(args.out) if args.out else results_folder(params)   # recorded once it exists (output_folder)
    nb_params, nb_raw = _notebook_values(args.notebook_param)
    reserved = set(RESERVED) & set(nb_params)
    if reserved:
        raise ParamsError("<command line>", sorted(reserved)[0], "set it with --profile/--params/--set/--out")
    # which notebooks, and each one's -p parameters checked against its parameters cell: all
    # before the results folder, a cluster or a kernel exists
    todo = list(nbs.select(args.only))
    per_notebook = nbs.notebook_parameters(todo, nb_params, nb_raw, reserved=RESERVED)
    _results_folder(out)
    output_folder(params, args.out)       # the default folder of other parameters than the profile's: its params.yaml
    print(f"regenerate: profile {params.profile} ({params.source}), hash {params.digest()}, "
          f"{len(todo)} notebook(s) -> {out}", flush=True)
    _warn_duration(params)
    for stale in safeio.remove_stale_temps(out / "notebooks"):   # of a regenerate that was killed
        print(f"  removed the temporary notebook {stale.name} of an interrupted run", flush=True)
    env_force = os.environ.get("RFSTUDY_FORCE")
    env_saved = {k: os.environ.get(k) for k in (ex.SCHEDULER_ENV, ex.EXECUTOR_ENV)}
    executor, address = ex.resolve(params, args.executor or None, args.scheduler or None)
    os.environ[ex.EXECUTOR_ENV] = executor
    cluster = None
    if executor == "dask":
        if not address:   # one LocalCluster for every notebook: the kernels reach it by its address
            cluster = ex.start_local_cluster(int(params.run.workers))
            address = cluster.scheduler_address
        os.environ[ex.SCHEDULER_ENV] = address
        n = len(cluster.workers) if cluster is not None else "its"
        print(f"regenerate: runs on Dask at {address} ({n} worker(s), "
              f"{ex.study_threads(params)} torch thread(s) each)"
              + (f"; dashboard {cluster.dashboard_link}" if cluster is not None else ""), flush=True)
    if args.force:
        # read by rfstudy.study.store: each run is recomputed once per token, so the notebooks of one
        # `regenerate --force` share the runs they recompute
        os.environ["RFSTUDY_FORCE"] = f"regenerate-{time.time_ns()}"
    handlers = {}
    for sig in _STOP_SIGNALS:
        if signal.getsignal(sig) is not signal.SIG_IGN:   # keep `nohup`'s ignored SIGHUP, `&`'s SIGINT
            handlers[sig] = signal.signal(sig, _on_signal)
    import logging

    from nbclient.exceptions import DeadKernelError

    pm_log = logging.getLogger("papermill")
    pm_log.addFilter(_QuietDeadKernel)
    tmp = None
    children: list = []
    watcher = ex.RunWatcher(address) if executor == "dask" else None
    if watcher is not None:
        watcher.__enter__()
    try:
        if args.notebook_jobs > 1 and len(todo) > 1:
            if watcher is not None:
                watcher.live = False    # several notebooks print at once: one line per run, no bar
            return _regenerate_concurrently(todo, args, params, out, executor, address, per_notebook, children)
        for nb in todo:
            target = out / "notebooks" / f"{nb.name}.ipynb"
            tmp = safeio.temp_path(target)  # unique to this process; ends in .ipynb for papermill
            t0 = time.perf_counter()
            extra = per_notebook[nb.name]
            print(f"  {nb.name} ..." + (f" (with {extra})" if extra else ""), flush=True)
            if watcher is not None:
                watcher.reset()
            try:
                pm.execute_notebook(
                    str(nb.path), str(tmp), kernel_name="python3", cwd=str(nb.path.parent),
                    progress_bar=False, log_output=False, kernel_manager_class=_kernel_manager_class(),
                    parameters={"profile": params.profile if not args.params else args.profile,
                                "params_file": str(Path(args.params).resolve()) if args.params else "",
                                "overrides": overrides, "out_dir": str(out.resolve()), **extra})
            except pm.PapermillExecutionError as exc:
                _kill_kernels()
                if tmp.exists():
                    os.replace(tmp, target)
                print(f"error: notebook {nb.name} failed in cell {exc.exec_count}: {exc.ename}: "
                      f"{exc.evalue.splitlines()[0] if exc.evalue else ''} (executed copy: {target})",
                      file=sys.stderr)
                return 1
            except DeadKernelError:
                how = _kernel_death(_KERNELS[-1]) if _KERNELS else "kernel died"
                _kill_kernels()
                if tmp.exists():
                    os.replace(tmp, target)
                print(f"error: notebook {nb.name}: {how} (executed copy so far: {target}; closed-loop runs "
                      f"resume from their checkpoints on the next call)", file=sys.stderr)
                return 1
            _kill_kernels()   # papermill shut it down already; this only makes sure
            os.replace(tmp, target)
            if watcher is not None:
                watcher.newline()   # end a live bar's line first
            print(f"  {nb.name} done in {time.perf_counter() - t0:.1f} s", flush=True)
    finally:
        if watcher is not None:
            watcher.__exit__(None, None, None)
        _stop_children(children)
        _kill_kernels()
        _remove_ipc_dir()
        pm_log.removeFilter(_QuietDeadKernel)
        if tmp is not None:
            tmp.unlink(missing_ok=True)
        for sig, old in handlers.items():
            signal.signal(sig, old)
        if env_force is None:
            os.environ.pop("RFSTUDY_FORCE", None)
        for k, v in env_saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        if cluster is not None:
            cluster.close()
        if executor != "dask" or cluster is not None:   # every writer was this machine's (not a remote scheduler's)
            _remove_interrupted_writes(out)
    figs = sorted((out / "figures").glob("*.png")) if (out / "figures").exists() else []
    print(f"regenerate: {len(figs)} figure(s) in {out / 'figures'}")
    print(f"regenerate: report {_write_index(out, params)}", flush=True)
    return 0


def _remove_interrupted_writes(out: Path) -> None:
    """The temp files of the writers this call stopped (a kernel killed by a signal in the middle of
    a run's checkpoint or metadata, a local worker closed): the interrupted writes go, their
    targets stay as they were. A live writer's temp file (another regenerate on the same folder)
    is kept (:func:`rfstudy.core.safeio.remove_stale_temps`)."""
    runs = sorted(p for p in (out / "runs").glob("*") if p.is_dir()) if (out / "runs").is_dir() else []
    for folder in [out / "notebooks", out / "tables", out / "figures", out / "pretrained", *runs]:
        if folder.is_dir():
            safeio.remove_stale_temps(folder)


def _write_index(out: Path, params) -> Path:
    from rfstudy.study.site import write_index

    return write_index(out, params)


def _regenerate_concurrently(todo, args, params, out: Path, executor: str, address: str, per_notebook: dict,
                             children: list) -> int:
    """``regenerate --notebook-jobs N``: every notebook of ``todo`` in a child ``regenerate --only``
    process, at most N at a time, all on this process's cluster (``--scheduler address``). The
    children inherit ``RFSTUDY_FORCE``; each gets only the ``-p`` parameters its notebook declares
    (``per_notebook``, checked already), as one JSON mapping.
    Returns 1 if any notebook failed (the others still finish), else 0."""
    import json
    import subprocess

    base = [sys.executable, "-m", "rfstudy", "regenerate", "--out", str(out.resolve()), "--executor", executor]
    base += ["--params", str(Path(args.params).resolve())] if args.params else ["--profile", args.profile]
    base += ["--scheduler", address] if address else []
    for kv in args.set:
        base += ["--set", kv]
    queue, failed, t0 = list(todo), [], time.perf_counter()
    print(f"regenerate: {len(todo)} notebooks, up to {args.notebook_jobs} at once", flush=True)
    running: dict = {}
    while queue or running:
        while queue and len(running) < args.notebook_jobs:
            nb = queue.pop(0)
            cmd = base + ["--only", nb.name]
            if per_notebook.get(nb.name):
                cmd += ["-p", json.dumps(per_notebook[nb.name])]
            proc = subprocess.Popen(cmd, cwd=str(REPO), preexec_fn=_die_with_parent(os.getpid()))
            children.append(proc)
            running[proc] = (nb, time.perf_counter())
        time.sleep(0.2)
        for proc in [q for q in running if q.poll() is not None]:
            nb, t_nb = running.pop(proc)
            children.remove(proc)
            if proc.returncode != 0:
                failed.append(nb.name)
            print(f"regenerate: {nb.name} {'done' if proc.returncode == 0 else f'FAILED (exit {proc.returncode})'} "
                  f"after {time.perf_counter() - t_nb:.1f} s", flush=True)
    figs = sorted((out / "figures").glob("*.png")) if (out / "figures").exists() else []
    print(f"regenerate: {len(figs)} figure(s) in {out / 'figures'}, {time.perf_counter() - t0:.1f} s")
    print(f"regenerate: report {_write_index(out, params)}", flush=True)
    if failed:
        print(f"error: notebook(s) failed: {', '.join(failed)} (their executed copies are in {out / 'notebooks'})",
              file=sys.stderr)
        return 1
    return 0


def _stop_children(children: list) -> None:
    """SIGTERM the child ``regenerate`` processes still running (each stops its kernel), then wait."""
    for proc in children:
        if proc.poll() is None:
            try:
                proc.send_signal(signal.SIGTERM)
            except OSError:
                pass
    for proc in children:
        try:
            proc.wait(timeout=30)
        except Exception:
            proc.kill()
    children.clear()


def _notebook_values(items: list[str]) -> tuple[dict, dict]:
    """The ``-p`` items as ``(values, text as written)``: each item is ``NAME=VALUE`` (several
    joined by ``;``) or a YAML mapping; values are parsed as YAML (rfstudy.core.params.parse_overrides),
    the text is kept for the notebooks' text parameters."""
    values: dict = {}
    raw: dict = {}
    for item in items:
        parsed = parse_overrides(item, source="<-p/--notebook-param>")
        values.update(parsed)
        if item.strip().startswith("{"):
            for k in parsed:
                raw.pop(k, None)
            continue
        for part in filter(None, (x.strip() for x in item.split(";"))):
            k, v = part.split("=", 1)
            raw[k.strip()] = v.strip()
    return values, raw


def _warn_duration(params) -> None:
    """Say up front when a profile is projected to take more than a day (rfstudy.core.budget)."""
    from rfstudy.core import budget

    seconds = budget.projected_seconds(params)
    if seconds > budget.DAY_S:
        print(f"warning: profile {params.profile} is projected to take about {budget.human(seconds)} of "
              f"compute ({budget.describe(params)}; cost model: rfstudy.core.budget)", file=sys.stderr, flush=True)


def _report(args) -> int:
    from rfstudy.study import report

    p = load(args.params or args.profile, **parse_overrides(_overrides(args.set)))
    results = Path(args.results) if args.results else results_folder(p)
    if not (results / "tables").is_dir():
        raise CommandError(f"{results}: no tables/ folder (run python -m rfstudy regenerate --profile {p.profile} first)")
    template = Path(args.template) if args.template else report.TEMPLATE
    if not template.is_file():
        raise CommandError(f"{template}: no such template")
    try:
        path = report.write(results, p, Path(args.write) if args.write else results / "findings.md", template=template)
    except report.ReportError as exc:
        raise CommandError(str(exc)) from None
    print(f"report: {path}", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    from rfstudy.core import envvars
    from rfstudy.core.runtime import limit_threads

    args = _parser().parse_args(argv)
    try:   # every RFSTUDY_* variable, before it is read (BLAS threads just below)
        envvars.check()
    except ParamsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    limit_threads()
    try:
        if args.command == "regenerate":
            return regenerate(args)
        if args.command == "check":
            p = load(args.params or args.profile, **parse_overrides(_overrides(args.set)))
            _warn_duration(p)
            print(f"{p.source}: ok (profile {p.profile}, hash {p.digest()})", flush=True)
            return 0
        if args.command == "report":
            return _report(args)
        if args.command == "runs":
            return _runs(args)
        if args.command == "compare":
            return _compare(args)
        if args.command == "notebooks":
            for nb in nbs.NOTEBOOKS:
                print(f"{nb.name}{'' if nb.path.exists() else '  (missing)'}")
            return 0
    except (ParamsError, CommandError, nbs.NotebookArgumentError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        signum = _SIGNALLED[-1] if _SIGNALLED else signal.SIGINT
        try:   # after a SIGHUP the terminal may be gone
            print(f"interrupted ({signal.Signals(signum).name}); the kernel is stopped, and closed-loop runs "
                  f"resume from their checkpoints on the next call", file=sys.stderr)
        except (OSError, ValueError):
            pass
        return 128 + int(signum)
    except OSError as exc:   # a full disk, a folder that vanished or cannot be written ...
        what = "no space left on device" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
        where = exc.filename or getattr(args, "out", "") or "?"
        print(f"error: {what}: {where}", file=sys.stderr)
        return 1
    return 0
