"""Long runs that survive: run keys, checkpoints, exact resume, result reuse.

One *run* is one closed loop of Algorithm 1 for a (method, Q, seed). :func:`execute` drives it
block by block and keeps it on disk under ``root/runs/<method>-Q<q>-s<seed>-<key>/``::

    ckpt-<block>.pt     checkpoints: the loop's state_dict after <block> blocks (newest few kept)
    result.parquet      the finished result table (one row per block)
    meta.json           what ran: key, parameters, code version, packages, git commit, timings,
                        and the result's SHA-256 and row count
    run.log             every message execute wrote about this run (resumed, reused, skipped ...)
    lock                flock'ed by the process working on the run (rfstudy.core.safeio.lock)

*Key.* ``<key>`` is :func:`rfstudy.study.keys.run_key`: the hash of everything that can change the
run's numbers (that module says what). A finished run whose key matches is *reused* (loaded, not
recomputed) once its file matches the SHA-256 and the row count recorded in ``meta.json``; a
result that does not (a damaged but still readable file, a file of another run, a missing
checksum) is reported by name and recomputed. ``force=True`` recomputes it.

*Concurrency.* Two processes may share a results folder: a run is computed under an exclusive
lock on its ``lock`` file, so a second process asking for the same run waits, then reuses the
first one's result; every file is written under a temp name unique to its writer
(:mod:`rfstudy.core.safeio`).

*Checkpoints.* Every ``params.run.checkpoint_every`` blocks the loop's ``state_dict()`` (models,
optimisers, buffers, normalisers, generators, scene and partial table: tensors and Python
scalars only) is serialised with ``torch.save``; the file holds ``{format, key, block, sha256,
payload}`` where ``payload`` is those bytes as a uint8 tensor and ``sha256`` their checksum. It is
written to a temporary file, flushed, fsync'ed and renamed with ``os.replace``, so a kill during a
write leaves the previous checkpoint intact. Loading uses ``torch.load(..., weights_only=True)``
twice (envelope, then payload): nothing unpickles arbitrary objects. Only the newest
``params.run.keep_checkpoints`` are kept; a finished run deletes its checkpoints.

*Resume.* A run that finds checkpoints resumes from the newest *valid* one. A truncated or
corrupt file, a checksum mismatch or a checkpoint of another key is reported by name on stderr
(and in ``run.log``) and skipped; with none valid the run starts afresh and says so.

*Self-consistent but wrong files* (a matching checksum is not enough). A checkpoint whose tensors
do not have this run's shapes and dtypes (against a fresh loop's ``state_dict``; a tensor whose
first dimension is 0 there is a buffer that grows, so only that dimension may differ), or whose
restored loop fails in its first block, is reported, set aside as ``ckpt-<block>.pt.bad-<UTC
time>`` and the next older checkpoint tried. A ``result.parquet`` without the columns the caller
requires (``required_columns``: :data:`rfstudy.study.runner.COLUMNS` for the study's runs), with rows of
another method, Q or seed, or blocks that are not ``0..n-1`` is not reused: set aside as
``result.parquet.bad-<UTC time>`` and the run recomputed. A folder (or a symbolic link, or any other
non-file) where ``lock``, ``run.log``, ``meta.json``, ``result.parquet`` or a checkpoint should be is
set aside the same way. Every set-aside is one line on stderr and in ``run.log``; nothing is
deleted. A run folder that is itself a symbolic link is refused (:class:`StoreError`): the store
never writes outside ``root/runs/``.

*Length.* Checkpoints, metadata, set-asides and the driver :func:`execute` are one module: the
resume logic reads all of them under one lock.

*Disk.* One checkpoint costs about the size of the loop's state; a run in progress holds at
most ``keep_checkpoints + 1`` of them (the new one is written before the oldest is pruned) and
a finished run none. Measured with ``python -m rfstudy.bench cost`` at the paper's sizes (Q = 9):
DDPM 64 MiB (U-Net, VAE, both Adam states, replay buffers preallocated at capacity), CNN 34 MiB,
KF / MUSIC / ESPRIT about 0.1 MiB, each plus about 1 KiB per block of result rows carried in the
state (about 70 MiB for a DDPM checkpoint near block L = 5000), so at most about 210 MiB of
checkpoints for the running DDPM run with ``keep_checkpoints = 2``. A finished run keeps
``result.parquet`` (about 0.6 KiB per block at Q = 9, about 3 MiB per paper run) and ``meta.json``.

*Length.* Over 400 lines on purpose: run keys, the folder layout, checkpoints, resume, reuse,
pruning and the locks all read and write one on-disk format, which one module keeps consistent.
"""
from __future__ import annotations

import hashlib
import inspect
import io
import json
import os
import platform
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, TextIO

import pandas as pd
import torch

import rfstudy
from rfstudy.core import runtime, safeio
from rfstudy.core.safeio import BAD_SUFFIX, set_aside  # noqa: F401  (the store's set-asides; re-exported)
from rfstudy.core.progress import RunProgress
from rfstudy.study.keys import code_version, key_parameters, run_dir, run_key

FORMAT = 1                      # checkpoint envelope version; bump when the layout changes
RESULT_NAME = "result.parquet"
META_NAME = "meta.json"
LOG_NAME = "run.log"
LOCK_NAME = "lock"               # flock'ed while a process works on the run (rfstudy.core.safeio.lock)
FORCE_ENV = "RFSTUDY_FORCE"     # set by `python -m rfstudy regenerate --force` (see execute)

class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used (truncated, corrupt, wrong checksum or foreign key)."""


class StoreError(RuntimeError):
    """A run folder the store refuses to use (a symbolic link: it would write outside the store)."""


def _not_a_file(path: Path) -> str | None:
    """What ``path`` is when it exists and is not a regular file (a folder, a link ...), else None."""
    if path.is_symlink():
        return "a symbolic link"
    if not path.exists() or path.is_file():
        return None
    return "a folder" if path.is_dir() else "not a regular file"


def _shape_problem(template: Any, state: Any, path: str = "") -> str | None:
    """Where ``state`` (a checkpoint's) does not fit ``template`` (a fresh loop's ``state_dict``):
    a tensor of another shape or dtype, or something else where the template has a tensor. Only
    what both hold is compared (entries that appear later, lists that grow); a tensor whose first
    dimension is 0 in the template is a growing buffer, so that dimension may differ."""
    if isinstance(template, torch.Tensor):
        if state is None:
            return None
        if not isinstance(state, torch.Tensor):
            return f"{path or 'the state'} is a {type(state).__name__}, not a tensor"
        ts, ss = tuple(template.shape), tuple(state.shape)
        if state.dtype != template.dtype:
            return f"tensor {path} is {state.dtype}, this run's is {template.dtype}"
        if ts != ss and not (len(ts) == len(ss) and ts and ts[0] == 0 and ts[1:] == ss[1:]):
            return f"tensor {path} has shape {list(ss)}, this run's has {list(ts)}"
        return None
    if isinstance(template, dict) and isinstance(state, dict):
        for k in template:
            if k in state:
                why = _shape_problem(template[k], state[k], f"{path}.{k}" if path else str(k))
                if why:
                    return why
    elif isinstance(template, (list, tuple)) and isinstance(state, (list, tuple)) and len(template) == len(state):
        for i, (a, b) in enumerate(zip(template, state)):
            why = _shape_problem(a, b, f"{path}[{i}]")
            if why:
                return why
    return None


def result_problem(table: pd.DataFrame, *, method: str, n_targets: int, seed: int,
                   required_columns=(), n_blocks: int | None = None) -> str | None:
    """Why a result table (checksum and row count already matched) is not this run's, or None:
    a required column missing, rows of another method, Q or seed, blocks that are not 0..n-1,
    or (with ``n_blocks``) another number of rows."""
    missing = [c for c in required_columns if c not in table.columns]
    if missing:
        return f"wrong schema: missing column(s) {missing[:6]}{' ...' if len(missing) > 6 else ''}"
    for col, want in (("method", str(method)), ("Q", int(n_targets)), ("seed", int(seed))):
        if col in table.columns and len(table) and not (table[col] == want).all():
            other = sorted({str(v) for v in table[col].unique()})[:3]
            return f"rows of {col} {', '.join(other)}, not {want}"
    if "block" in table.columns:
        try:
            blocks_ok = [int(b) for b in table["block"]] == list(range(len(table)))
        except (TypeError, ValueError):
            blocks_ok = False
        if not blocks_ok:
            return "its blocks are not 0..n-1"
    if "phase" in table.columns and not set(table["phase"].astype(str)) <= {"training", "inference"}:
        return "unknown phase values"
    if n_blocks is not None and len(table) != int(n_blocks):
        return f"{len(table)} rows, the run has {int(n_blocks)} blocks"
    return None


# Atomic writes ----------------------------------------------------------------------------------
# Checkpoints ------------------------------------------------------------------------------------
def checkpoint_path(directory: Path, block: int) -> Path:
    return Path(directory) / f"ckpt-{int(block)}.pt"


def list_checkpoints(directory: Path) -> list[tuple[int, Path]]:
    """``(block, path)`` of the checkpoint files in ``directory``, newest (largest block) first."""
    out = []
    for p in Path(directory).glob("ckpt-*.pt"):
        if p.is_symlink() or not p.is_file():
            continue
        try:
            out.append((int(p.stem.split("-", 1)[1]), p))
        except ValueError:
            continue
    return sorted(out, reverse=True)


def save_checkpoint(path: Path, state: dict, *, key: str, block: int, elapsed_s: float = 0.0) -> int:
    """Write a checkpoint atomically; returns its size in bytes. ``elapsed_s``: compute time of
    the run up to this block (summed over the processes that ran it)."""
    buf = io.BytesIO()
    torch.save(state, buf)
    payload = buf.getvalue()
    envelope = {"format": FORMAT, "key": key, "block": int(block), "elapsed_s": float(elapsed_s),
                "sha256": hashlib.sha256(payload).hexdigest(),
                "payload": torch.frombuffer(bytearray(payload), dtype=torch.uint8)}
    safeio.atomic_write(Path(path), lambda f: torch.save(envelope, f))
    return Path(path).stat().st_size


def load_checkpoint(path: Path, *, key: str, with_elapsed: bool = False):
    """``(block, state)`` of a checkpoint (``(block, state, elapsed_s)`` with ``with_elapsed``),
    or :class:`CheckpointError` saying why it is unusable."""
    path = Path(path)
    try:
        env = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, garbage bytes, disallowed pickle global ...
        raise CheckpointError(f"{path.name}: unreadable ({type(exc).__name__}: {str(exc)[:120]})") from None
    if not isinstance(env, dict) or env.get("format") != FORMAT:
        raise CheckpointError(f"{path.name}: not a checkpoint of format {FORMAT}")
    if env.get("key") != key:
        raise CheckpointError(f"{path.name}: foreign checkpoint (key {env.get('key')}, this run {key})")
    payload = env["payload"].numpy().tobytes()
    if hashlib.sha256(payload).hexdigest() != env.get("sha256"):
        raise CheckpointError(f"{path.name}: checksum mismatch (corrupt payload)")
    try:
        state = torch.load(io.BytesIO(payload), map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"{path.name}: payload unreadable ({type(exc).__name__})") from None
    if with_elapsed:
        return int(env["block"]), state, float(env.get("elapsed_s", 0.0))
    return int(env["block"]), state


def prune_checkpoints(directory: Path, keep: int) -> list[Path]:
    """Delete all but the ``keep`` newest checkpoints; returns the deleted paths."""
    gone = [p for _, p in list_checkpoints(directory)[keep:]]
    for p in gone:
        p.unlink(missing_ok=True)
    return gone


# Metadata ---------------------------------------------------------------------------------------
def git_commit() -> str | None:
    """The library's git commit (``-dirty`` with uncommitted changes to tracked files), or None."""
    try:
        root = Path(rfstudy.__file__).resolve().parent.parent
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=5)
        if out.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def _versions() -> dict:
    import numpy

    return {"python": platform.python_version(), "numpy": numpy.__version__,
            "torch": torch.__version__, "pandas": pd.__version__, "rfstudy": rfstudy.__version__,
            "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "arithmetic": runtime.arithmetic()}


# public names (run tables' metadata use them too): git_commit above
versions = _versions


def read_meta(directory: Path) -> dict | None:
    try:
        return json.loads((Path(directory) / META_NAME).read_text())
    except (OSError, ValueError):
        return None


def _write_meta(directory: Path, meta: dict) -> None:
    text = json.dumps(meta, indent=2, sort_keys=True, default=str)
    safeio.atomic_write(Path(directory) / META_NAME, lambda f: f.write(text), mode="w")


# The driver -------------------------------------------------------------------------------------
def _build(make_loop, params, method, n_targets, seed):
    """``make_loop()`` if it takes no arguments, else ``make_loop(params, method, n_targets, seed)``
    (so both ``ClosedLoop`` itself and ``lambda: ClosedLoop(...)`` work)."""
    try:
        sig = inspect.signature(make_loop)
        needs_args = any(p.default is p.empty and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)
                         for p in sig.parameters.values())
    except (TypeError, ValueError):
        needs_args = True
    return make_loop(params, method, n_targets, seed) if needs_args else make_loop()


def _read_result(path: Path) -> pd.DataFrame:
    return pd.read_parquet(path)


def _write_result(path: Path, table: pd.DataFrame) -> str:
    """Write the result atomically; returns the SHA-256 of the bytes written."""
    buf = io.BytesIO()
    table.to_parquet(buf, index=False)
    data = buf.getvalue()
    safeio.atomic_write(path, lambda f: f.write(data))
    return hashlib.sha256(data).hexdigest()


def check_result(directory: Path, meta: dict | None, key: str) -> str | None:
    """Why the finished result in ``directory`` must not be reused, or None if it may be: the
    metadata must say ``finished`` under ``key`` and record the file's SHA-256 and row count
    (written by :func:`execute`), and the file must match both."""
    path = Path(directory) / RESULT_NAME
    if not meta or meta.get("status") != "finished" or not path.is_file():
        return f"meta.json says {(meta or {}).get('status', 'nothing')!r}, not 'finished'"
    if meta.get("key") != key:
        return f"metadata of another key ({meta.get('key')}, this run {key})"
    recorded = meta.get("result_sha256")
    if not recorded:
        return "no checksum recorded in meta.json"
    actual = safeio.sha256_file(path)
    if actual != recorded:
        return f"checksum mismatch (meta.json {recorded[:12]}..., file {actual[:12]}...)"
    return None


def execute(make_loop, *, params, method: str, n_targets: int, seed: int, root,
            force: bool = False, progress: bool | str = True, stream: TextIO | None = None,
            required_columns=()) -> pd.DataFrame:
    """Run (or resume, or reuse) one closed loop and return its result table.

    Parameters
    ----------
    make_loop : callable
        Builds a fresh loop with ``step() -> dict``, ``block``, ``done``, ``table()``,
        ``state_dict()`` and ``load_state_dict(state)`` (:class:`rfstudy.study.closed_loop.ClosedLoop`).
        Called as ``make_loop()`` when it takes no arguments, else as
        ``make_loop(params, method, n_targets, seed)``.
    params : rfstudy.core.params.Params
        The effective parameters; ``run.checkpoint_every`` and ``run.keep_checkpoints`` steer
        the checkpoints, ``system.n_blocks`` (L) the progress total.
    method, n_targets, seed
        The run: method name, Q and the scene seed (all part of the run key).
    root : path
        Results root; the run lives in :func:`run_dir`.
    force : bool
        Recompute even when a finished run with the same key exists (its checkpoints and
        result are discarded first). The environment variable ``RFSTUDY_FORCE`` does the same
        for every run: ``1`` recomputes on every call; any other value is a token, and a run
        is recomputed once per token (so the notebooks of one ``regenerate --force``, run in
        separate kernels, share the recomputed runs instead of recomputing them again).
    progress : bool or str
        ``True``/``"auto"``: tqdm bar on a terminal, a log line every ~L/10 blocks otherwise;
        ``"bar"``, ``"log"``; ``False``/``"off"``: no progress (messages are still written).
    stream : text stream
        Where messages and progress go (default ``sys.stderr``).
    required_columns : sequence of str
        Columns a finished result must have to be reused (with its rows of this method, Q and
        seed and L blocks); a result without them is set aside and recomputed.

    Returns
    -------
    pandas.DataFrame
        The finished table as read back from ``result.parquet`` (identical whether computed,
        resumed or reused). ``table.attrs["store"]`` holds ``status`` (``computed`` |
        ``resumed`` | ``reused``), ``run_dir``, ``key`` and ``resumed_from`` (block or None).
    """
    directory = run_dir(root, params, method, n_targets, seed)
    out = stream if stream is not None else sys.stderr
    label = f"{method} Q={int(n_targets)} seed={int(seed)}"
    if directory.is_symlink():
        raise StoreError(f"{directory}: the run folder is a symbolic link (to {os.readlink(directory)}); the "
                         f"store writes only inside {directory.parent}: remove the link")
    if directory.is_file():        # a file where the run folder should be
        aside = set_aside(directory)
        print(f"[{label}] warning: {directory.name} is a file, not a run folder; set aside as {aside.name}",
              file=out, flush=True)
    directory.mkdir(parents=True, exist_ok=True)
    # a folder or a link where the lock, the log or a checkpoint should be (none of the store's
    # writers makes one, so this is safe before the lock is held)
    for path in [directory / LOCK_NAME, directory / LOG_NAME] + sorted(directory.glob("ckpt-*.pt")):
        what = _not_a_file(path)
        if what:
            aside = set_aside(path)
            _log(directory, f"[{label}] warning: {path.name} of {directory.name} is {what}, not a file; set aside "
                            f"as {aside.name}", out)

    def waiting(holder: str) -> None:
        print(f"[{label}] waiting for process {holder}, which holds {directory.name}", file=out, flush=True)

    # One process at a time per run: a second one waits here, then finds the result and reuses it.
    with safeio.lock(directory / LOCK_NAME, on_wait=waiting):
        return _execute_locked(make_loop, params=params, method=method, n_targets=n_targets,
                               seed=seed, root=root, force=force, progress=progress, stream=stream,
                               required_columns=required_columns)


def _log(directory: Path, line: str, stream: TextIO, bar: RunProgress | None = None) -> None:
    """``line`` on ``stream`` (through the progress bar when one is drawn) and in the run's log."""
    (bar.write(line) if bar is not None else print(line, file=stream, flush=True))
    stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
    with open(Path(directory) / LOG_NAME, "a") as f:
        f.write(f"{stamp} {line}\n")


def _execute_locked(make_loop, *, params, method: str, n_targets: int, seed: int, root,
                     force: bool = False, progress: bool | str = True, stream: TextIO | None = None,
                     required_columns=()) -> pd.DataFrame:
    """:func:`execute` with the run's lock held."""
    mode = {True: "auto", False: "off"}.get(progress, progress)
    from rfstudy.core import envvars

    token = envvars.force()       # "" when unset or 0/false/no; a bad value: one message naming it
    stream = stream if stream is not None else sys.stderr
    key = run_key(params, method, n_targets, seed)
    directory = run_dir(root, params, method, n_targets, seed)
    directory.mkdir(parents=True, exist_ok=True)
    label = f"{method} Q={int(n_targets)} seed={int(seed)}"
    result_path = directory / RESULT_NAME

    def say(msg: str, bar: RunProgress | None = None) -> None:
        _log(directory, f"[{label}] {msg}", stream, bar)

    for path in (directory / META_NAME, directory / RESULT_NAME):   # a folder where a file should be
        what = _not_a_file(path)
        if what:
            say(f"warning: {path.name} of {directory.name} is {what}, not a file; set aside as "
                f"{set_aside(path).name}")

    # 1. Reuse a finished run with the same key. --------------------------------------------
    meta = read_meta(directory)
    if token and not force:
        # RFSTUDY_FORCE=<token> recomputes every run once per token: a run already recomputed
        # under this token (by an earlier notebook of the same `regenerate --force`) is reused.
        force = token.lower() in ("1", "true", "yes") or not meta or meta.get("force_token") != token
    if not force and result_path.is_file():
        why, table = check_result(directory, meta, key), None
        if why is None:
            try:
                table = _read_result(result_path)
            except Exception as exc:  # a damaged result: recompute
                why = f"unreadable ({type(exc).__name__})"
        if why is None and len(table) != meta.get("n_rows"):
            why = f"{len(table)} rows, meta.json records {meta.get('n_rows')}"
        wrong = None
        if why is None:      # the checksum matches: is it this run's table?
            wrong = why = result_problem(table, method=method, n_targets=n_targets, seed=seed,
                                         required_columns=required_columns,
                                         n_blocks=int(params.system.n_blocks) if required_columns else None)
        if why is None:
            say(f"reused {directory.name} (finished {meta.get('finished')}, {len(table)} rows)")
            table.attrs["store"] = {"status": "reused", "run_dir": str(directory), "key": key,
                                    "resumed_from": None}
            return table
        if wrong:
            say(f"warning: {result_path.name} of {directory.name} not reused: {why}; set aside as "
                f"{set_aside(result_path).name}; recomputing")
        else:
            say(f"{result_path.name} of {directory.name} not reused: {why}; recomputing")
            result_path.unlink(missing_ok=True)
    if force:
        for _, p in list_checkpoints(directory):
            p.unlink(missing_ok=True)
        result_path.unlink(missing_ok=True)
        say("force: recomputing from block 0")
    for stale in safeio.remove_stale_temps(directory):  # writes interrupted by a kill
        say(f"removed interrupted write {stale.name}")

    # 2. Build the loop and resume from the newest valid checkpoint. -------------------------
    def resume(candidates):
        """``(loop, block, compute seconds, path)`` from the newest usable checkpoint of
        ``candidates``, else a fresh loop and ``(None, 0.0, None)``."""
        loop = _build(make_loop, params, method, n_targets, seed)
        template = loop.state_dict() if candidates else None
        for block, path in candidates:
            try:
                ck_block, state, ck_elapsed = load_checkpoint(path, key=key, with_elapsed=True)
            except CheckpointError as exc:
                say(f"skipping checkpoint {exc}")
                continue
            wrong = _shape_problem(template, state)
            if wrong:   # checksum fine, contents not this run's: keep it aside, never load it again
                say(f"warning: skipping checkpoint {path.name}: {wrong}; set aside as {set_aside(path).name}")
                continue
            try:
                loop.load_state_dict(state)
            except Exception as exc:  # a state that does not fit this loop (e.g. code changed shape)
                say(f"skipping checkpoint {path.name}: does not load into this loop "
                    f"({type(exc).__name__}: {str(exc)[:120]})")
                loop = _build(make_loop, params, method, n_targets, seed)
                continue
            if int(loop.block) != ck_block:
                say(f"skipping checkpoint {path.name}: restored loop is at block {loop.block}, "
                    f"not {ck_block}")
                loop = _build(make_loop, params, method, n_targets, seed)
                continue
            say(f"resumed from {path.name} (block {ck_block}/{params.system.n_blocks}, "
                f"{ck_elapsed:.1f} s of compute kept)")
            return loop, ck_block, ck_elapsed, path
        return loop, None, 0.0, None

    found = list_checkpoints(directory)
    candidates, stepped = found, 0
    t0 = time.perf_counter()
    while True:
        loop, resumed_from, before_s, used = resume(candidates)
        if used is None or loop.done:
            break
        # the restored loop's first block: a state that loads but does not compute (a tensor of
        # another shape the template could not see, e.g. one that is None in a fresh loop) fails here
        try:
            loop.step()
            stepped = 1
            break
        except (ArithmeticError, AttributeError, LookupError, RuntimeError, TypeError, ValueError) as exc:
            say(f"warning: checkpoint {used.name} does not run: its first block fails ({type(exc).__name__}: "
                f"{str(exc)[:120]}); set aside as {set_aside(used).name}")
            candidates = [(b, p) for b, p in candidates if b < resumed_from]
            t0 = time.perf_counter()
    if resumed_from is None and found:
        say("no valid checkpoint; starting afresh from block 0")

    # 3. Step to the end, checkpointing every `checkpoint_every` blocks. ---------------------
    every, keep = int(params.run.checkpoint_every), int(params.run.keep_checkpoints)
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    meta = {"key": key, "status": "running", "method": method, "n_targets": int(n_targets),
            "seed": int(seed), "profile": params.profile, "params_digest": params.digest(),
            "code_version": code_version(), "git_commit": git_commit(), "versions": _versions(),
            "host": platform.node(), "started": started, "resumed_from": resumed_from,
            "force_token": token or None,
            "key_parameters": key_parameters(params, method, n_targets, seed)}
    _write_meta(directory, meta)
    ckpt_bytes = None
    with RunProgress(int(params.system.n_blocks), label, initial=int(loop.block) - stepped, mode=mode,
                     stream=stream) as bar:
        while stepped or not loop.done:
            if not stepped:
                loop.step()
            stepped = 0
            bar.update(1)
            if loop.block % every == 0 and not loop.done:
                ckpt_bytes = save_checkpoint(checkpoint_path(directory, loop.block),
                                             loop.state_dict(), key=key, block=loop.block,
                                             elapsed_s=before_s + time.perf_counter() - t0)
                prune_checkpoints(directory, keep)

    # 4. Write the result atomically, then drop the checkpoints. -----------------------------
    table = loop.table()
    digest = _write_result(result_path, table)
    meta.update(status="finished", finished=datetime.now(timezone.utc).isoformat(timespec="seconds"),
                wall_s=round(time.perf_counter() - t0, 3), n_rows=int(len(table)), result_sha256=digest,
                compute_s=round(before_s + time.perf_counter() - t0, 3),
                checkpoint_bytes=ckpt_bytes)
    _write_meta(directory, meta)
    prune_checkpoints(directory, 0)
    status = "resumed" if resumed_from is not None else "computed"
    say(f"{status} {directory.name}: {len(table)} rows in {meta['wall_s']:.1f} s")
    table = _read_result(result_path)
    table.attrs["store"] = {"status": status, "run_dir": str(directory), "key": key,
                            "resumed_from": resumed_from}
    return table


def inventory(root) -> pd.DataFrame:
    """One row per run folder under ``root/runs/``: method, Q, seed, key, status (``finished`` |
    ``partial`` | ``empty``), newest checkpoint block, compute seconds, and bytes on disk."""
    rows = []
    for d in sorted((Path(root) / "runs").glob("*-Q*-s*-*")):
        if not d.is_dir():
            continue
        meta = read_meta(d) or {}
        ckpts = list_checkpoints(d)
        finished = meta.get("status") == "finished" and (d / RESULT_NAME).is_file()
        method, q, s, key = d.name.rsplit("-", 3)
        rows.append({"run": d.name, "method": method, "Q": int(q[1:]), "seed": int(s[1:]), "key": key,
                     "status": "finished" if finished else ("partial" if ckpts else "empty"),
                     "newest_checkpoint": ckpts[0][0] if ckpts else None,
                     "compute_s": meta.get("compute_s"),
                     "bytes": sum(p.stat().st_size for p in d.iterdir() if p.is_file())})
    return pd.DataFrame(rows, columns=["run", "method", "Q", "seed", "key", "status",
                                       "newest_checkpoint", "compute_s", "bytes"])


def prune(root, *, statuses=(), methods=()) -> tuple[list[str], list[str]]:
    """Remove the run folders under ``root/runs/`` whose status is in ``statuses`` (``partial``,
    ``empty``, ``finished``) or whose method is in ``methods``; a run another process is working
    on (its ``lock`` held) is left alone. Returns ``(removed, in use)`` folder names."""
    import shutil

    inv = inventory(root)
    pick = inv[inv["status"].isin(list(statuses)) | inv["method"].isin(list(methods))]
    removed, busy = [], []
    for name in pick["run"]:
        d = Path(root) / "runs" / name
        lock = d / LOCK_NAME
        if lock.is_symlink():                 # not ours to open: the folder goes, its link with it
            shutil.rmtree(d)
            removed.append(name)
            continue
        with safeio.try_lock(lock) as free:
            if not free:
                busy.append(name)
                continue
            shutil.rmtree(d)
            removed.append(name)
    return removed, busy
