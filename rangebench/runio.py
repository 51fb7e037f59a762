"""Run folders and atomic file writes: nothing is ever half-written under its final name."""

from __future__ import annotations

import errno
import json
import os
import platform
import subprocess
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from rangebench.env import PROJECT_ROOT


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.bool_,)):
        return bool(o)
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def to_json(obj: Any, indent: int | None = 2) -> str:
    """JSON text with numpy values converted; NaN becomes null."""
    return json.dumps(_nan_to_none(obj), default=_default, indent=indent, allow_nan=False)


def _nan_to_none(o):
    if isinstance(o, float) and not np.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _nan_to_none(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_nan_to_none(v) for v in o]
    if isinstance(o, np.ndarray) and o.dtype.kind == "f":
        return _nan_to_none(o.tolist())
    if isinstance(o, np.floating):
        return _nan_to_none(float(o))
    return o


@contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path beside ``path``; it is renamed onto ``path`` only when the
    block finishes without an exception (otherwise removed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def is_disk_full(e: BaseException) -> bool:
    """Whether an error is the file system running out of space (or quota)."""
    return isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT)


@contextmanager
def disk_full_is_one_line(folder: str | Path, resumes: bool = True):
    """Turn "no space left on device" inside the block into one ``RangebenchError``
    naming ``folder`` (files are written atomically, so nothing half-written is left)."""
    from rangebench.errors import RangebenchError

    try:
        yield
    except OSError as e:
        if not is_disk_full(e):
            raise
        what = f" writing {Path(e.filename).name}" if e.filename else ""
        again = "; free space and rerun the same command: it resumes where it stopped" if resumes else \
            "; free space and rerun"
        raise RangebenchError(f"{folder}: disk full (no space left on the device{what}){again}") from None


def publish(src: str | Path, dst: str | Path) -> None:
    """Rename a finished ``src`` (file or folder) to ``dst``; when another process got
    there first (``dst`` exists and the rename fails), keep theirs: a cache entry is the
    same whoever made it."""
    try:
        os.rename(src, dst)
    except OSError:
        if not Path(dst).exists():
            raise


def write_text_atomic(path: str | Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json_atomic(path: str | Path, obj: Any, indent: int | None = 2) -> Path:
    return write_text_atomic(path, to_json(obj, indent) + "\n")


def read_json_doc(path: str | Path, what: str, kind: type | None = dict):
    """JSON of a file the project wrote (a manifest, a state file), as ``kind``; one
    ``RangebenchError`` naming the file when it is missing, unreadable, not JSON or not
    a ``kind`` (e.g. a manifest that is a list)."""
    from rangebench.errors import file_error

    path = Path(path)
    if not path.exists():
        raise file_error(path, f"{what} not found")
    try:
        doc = json.loads(path.read_bytes())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise file_error(path, f"{what} is not valid JSON ({e}); delete or restore the file") from None
    except OSError as e:
        raise file_error(path, f"{what} cannot be read ({e.strerror or e})") from None
    if kind is not None and not isinstance(doc, kind):
        raise file_error(path, f"{what}: expected a JSON {'object' if kind is dict else kind.__name__}, "
                               f"got a {type(doc).__name__}")
    return doc


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB chunks)."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def git_revision() -> str:
    """Current git revision of the project (with ``-dirty`` when the tree has changes)."""
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=PROJECT_ROOT, capture_output=True,
                             text=True, timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=PROJECT_ROOT,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return (rev or "unknown") + ("-dirty" if dirty else "")
    except Exception:
        return "unknown"


def versions() -> dict:
    """Versions of the libraries that shape results."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("rangebench", "numpy", "torch", "ultralytics", "opencv-python-headless", "pyrender-maintained",
                "anny", "mannequin-x", "rerun-sdk", "pymavlink", "av"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            pass
    return out


def cpu_description() -> str:
    """The CPU in a few words, with the vector units that change numerics: e.g.
    ``"AMD EPYC (avx2; no avx512, no amx)"`` (Linux ``/proc/cpuinfo``; elsewhere
    ``platform.processor()``)."""
    name, flags = platform.processor() or "unknown CPU", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and name in ("", "unknown CPU", platform.processor()):
                name = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
                break
    except OSError:
        return name
    have = [f for f in ("avx2", "avx512f", "avx512_bf16", "amx_bf16") if f in flags]
    lacks = [f for f in ("avx512", "amx") if not any(x.startswith(f) for x in flags)]
    return f"{name} ({', '.join(have) or 'no avx2'}" + (f"; no {', no '.join(lacks)})" if lacks else ")")


def runs_root() -> Path:
    """Where run folders go by default (``RANGEBENCH_RUNS`` overrides)."""
    return Path(os.environ.get("RANGEBENCH_RUNS") or Path.cwd() / "runs")


def latest_run(root: str | Path | None = None) -> Path | None:
    """Most recently modified run folder (one holding a ``manifest.json``)."""
    root = Path(root) if root else runs_root()
    if not root.is_dir():
        return None
    runs = [p for p in root.iterdir() if (p / "manifest.json").exists()]
    return max(runs, key=lambda p: (p / "manifest.json").stat().st_mtime) if runs else None
