"""Writes that two processes can share a folder with: unique temp names, atomic renames, locks.

Every file the study writes into a results folder (run results, checkpoints, metadata, tables,
figures, executed notebooks) is first written to a temporary file in the *same* directory whose
name is unique to the writer (:func:`temp_path`: ``.tmp-<pid>-<random>-<name>``), flushed and
fsync'ed, then renamed over the target with ``os.replace``. Two processes writing the same target
therefore never share a temp file; the last rename wins and a reader sees either the old or the
new file, never a mixture. A kill during a write leaves only a temp file, which
:func:`remove_stale_temps` deletes when its writer is gone.

:func:`lock` serialises the writers of one closed-loop run (``fcntl.flock`` on a lock file in the
run folder): a second process waits for the first and then reuses its finished result. The kernel
releases the lock when its holder dies, so a killed run never leaves a stale lock.

:func:`set_aside` renames a file the study cannot use (a damaged checkpoint, result or shared
pre-trained model) to ``<name>.bad-<UTC time>``: kept for inspection, never deleted.
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import secrets
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterator

TEMP_PREFIX = ".tmp-"
BAD_SUFFIX = ".bad-"    # a set-aside file: <name>.bad-<UTC time>


def set_aside(path: str | os.PathLike) -> Path:
    """Rename ``path`` (a file, a folder, a link) to ``<name>.bad-<UTC time>`` next to it and return
    the new path: kept for inspection, never deleted, and no longer under a name the study reads."""
    path = Path(path)
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
    aside = path.with_name(f"{path.name}{BAD_SUFFIX}{stamp}")
    n = 0
    while aside.exists() or aside.is_symlink():
        n += 1
        aside = path.with_name(f"{path.name}{BAD_SUFFIX}{stamp}-{n}")
    os.rename(path, aside)
    return aside


def temp_path(path: str | os.PathLike) -> Path:
    """A temp name next to ``path`` unique to this writer: ``.tmp-<pid>-<8 hex>-<name>`` (the
    target's own extension last, for writers that infer the format from it)."""
    path = Path(path)
    return path.with_name(f"{TEMP_PREFIX}{os.getpid()}-{secrets.token_hex(4)}-{path.name}")


def _pid_of(tmp: Path) -> int | None:
    """The writer's pid encoded in a :func:`temp_path` name, or None (another name)."""
    try:
        return int(tmp.name[len(TEMP_PREFIX):].split("-", 1)[0])
    except ValueError:
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # someone else's live process
        return True
    return True


def remove_stale_temps(directory: str | os.PathLike, patterns: tuple[str, ...] = (TEMP_PREFIX + "*", ".*.tmp")
                       ) -> list[Path]:
    """Delete the temp files in ``directory`` whose writer is no longer running (``.tmp-<pid>-*``
    of a dead pid; names of the older ``.<name>.tmp`` form always); returns what was deleted.
    The temp file of a live writer, this process included, is left alone."""
    gone = []
    for pattern in patterns:
        for tmp in Path(directory).glob(pattern):
            pid = _pid_of(tmp)
            if pid is not None and _alive(pid):
                continue
            try:
                tmp.unlink()
            except FileNotFoundError:
                continue
            gone.append(tmp)
    return gone


def atomic_write(path: str | os.PathLike, write: Callable[[Any], None], mode: str = "wb") -> None:
    """``write(f)`` into a unique temp file next to ``path``, fsync, then ``os.replace``. On any
    error (a full disk included) the temp file is removed and the target is left as it was."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        with open(tmp, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write(path, lambda f: f.write(text), mode="w")


def sha256_file(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            h.update(block)
    return h.hexdigest()


@contextlib.contextmanager
def try_lock(path: str | os.PathLike) -> Iterator[bool]:
    """Try once, without waiting, for the exclusive ``flock`` on ``path`` (created if missing):
    yields True while it is held, False when another process holds it (nothing is held then)."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        yield True
    finally:
        os.close(fd)   # closing the descriptor releases the flock


@contextlib.contextmanager
def lock(path: str | os.PathLike, on_wait: Callable[[str], None] | None = None) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (created if missing). If another process holds it,
    ``on_wait(holder)`` is called once (``holder``: the pid it wrote, or ``"?"``) and the call
    blocks until the lock is free (a signal handler that raises still interrupts the wait). The
    lock file stays; it holds the pid of the last holder."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if on_wait is not None:
                try:
                    holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                except OSError:
                    holder = "?"
                on_wait(holder)
            fcntl.flock(fd, fcntl.LOCK_EX)
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)   # closing the descriptor releases the flock
