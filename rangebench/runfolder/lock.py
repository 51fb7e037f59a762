"""One writer per run folder: ``place`` and ``eval`` hold ``<run>/.lock`` while they write.

The lock file is created whole (written under a private name, then hard-linked onto
``.lock``, which fails when one exists) and holds who took it: pid, host, command, the
command line and since when (UTC). A second writer is refused in one line naming the
holder. A lock whose process is gone (same host, no such pid: the writer was killed) is
stale and taken over. Creating the lock is also the first write into the folder, so a
read-only folder is one line before any work.
"""

from __future__ import annotations

import errno
import json
import os
import socket
import sys
import time
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Iterator

from rangebench.errors import RangebenchError

LOCK = ".lock"
_held: set[Path] = set()  # folders this process holds (re-entrant: a study places, then evaluates)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _holder(lock: Path) -> dict | None:
    """The lock's record, or None when it cannot be read (gone meanwhile, or not ours)."""
    try:
        doc = json.loads(lock.read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and isinstance(doc.get("pid"), int) else None


def _stale(holder: dict | None) -> bool:
    """A lock of a process that is gone (on this host), or one that is no lock record."""
    if holder is None:
        return True
    return holder.get("host") == socket.gethostname() and not _alive(holder["pid"])


def _record(command: str) -> dict:
    return {"pid": os.getpid(), "host": socket.gethostname(), "command": command,
            "argv": " ".join(sys.argv)[:300], "since": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}


def _busy(folder: Path, holder: dict) -> RangebenchError:
    where = "" if holder.get("host") == socket.gethostname() else f" on {holder.get('host')}"
    return RangebenchError(f"{folder}: in use by another rangebench {holder.get('command', '')} (pid {holder['pid']}"
                           f"{where}, since {holder.get('since', '?')}: {holder.get('argv', '')}); one writer at a "
                           f"time: wait for it to finish, or delete {folder / LOCK} if that process is gone")


def not_writable(folder: Path, command: str, e: OSError) -> Exception:
    """The one line for a run folder that cannot be written (disk full stays itself)."""
    if e.errno in (errno.ENOSPC, errno.EDQUOT):
        return e
    return RangebenchError(f"{folder}: run folder is not writable ({e.strerror or e}); {command} writes its outputs "
                           f"there: make it writable or copy the run to a folder you can write")


def _link_or_create(tmp: Path, lock: Path) -> None:
    """``lock`` made from the complete ``tmp`` in one step; FileExistsError when it exists."""
    try:
        os.link(tmp, lock)
    except FileExistsError:
        raise
    except OSError:  # a file system without hard links: exclusive create, then the record
        fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        with os.fdopen(fd, "w") as f:
            f.write(tmp.read_text())


def acquire(folder: Path, command: str) -> None:
    """Take ``folder``'s lock (see the module docstring) or raise the one line."""
    lock, tmp = folder / LOCK, folder / f"{LOCK}.{os.getpid()}.partial"
    try:
        tmp.write_text(json.dumps(_record(command)))
        for _ in range(3):
            try:
                _link_or_create(tmp, lock)
                return
            except FileExistsError:
                holder = _holder(lock)
                if not _stale(holder):
                    raise _busy(folder, holder) from None
                lock.unlink(missing_ok=True)  # a killed writer's: taken over
        raise RangebenchError(f"{folder}: could not take the run folder's lock {lock} (another process keeps "
                              f"taking it); rerun")
    except OSError as e:
        raise not_writable(folder, command, e) from None
    finally:
        with suppress(OSError):  # a read-only folder refuses even the unlink of a file it never got
            tmp.unlink(missing_ok=True)


def release(folder: Path) -> None:
    """Drop ``folder``'s lock if this process holds it."""
    lock = folder / LOCK
    holder = _holder(lock)
    if holder is not None and holder["pid"] == os.getpid():
        lock.unlink(missing_ok=True)


@contextmanager
def run_lock(folder: str | Path, command: str, *, create: bool = False) -> Iterator[None]:
    """Hold ``folder``'s lock for the block. ``create``: make the folder if missing (and
    remove it again if it is still empty at the end); otherwise a missing folder is left
    to the caller's own check (no lock)."""
    folder = Path(folder)
    key = folder.resolve()
    if key in _held or not (create or folder.is_dir()):  # held by an outer block of this process, or no folder
        yield
        return
    made = [d for d in (folder, *folder.parents) if not d.exists()]  # what mkdir makes, deepest first
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise not_writable(folder, command, e) from None
    acquire(folder, command)
    _held.add(key)
    try:
        yield
    finally:
        _held.discard(key)
        release(folder)
        _remove_if_empty(made)


def _remove_if_empty(folders: list[Path]) -> None:
    """Remove the folders the lock made (deepest first) while they are still empty: a
    writer that failed before writing anything leaves no folder behind."""
    for d in folders:
        with suppress(OSError):
            if any(d.iterdir()):
                return
            d.rmdir()
