"""Eval outputs committed together: written into a staging folder, then moved into the
run folder in one step, the eval manifest last.

``rangebench eval`` writes every output into ``<run>/.eval_staging/``. Only when all of
them are there does ``commit`` (1) write ``.eval_staging/COMMIT`` listing them, (2) mark
the current ``eval_manifest.json`` (if any) ``complete: false`` (3) rename each output
onto its final name, ``eval_manifest.json`` last, and (4) remove the staging folder.
An eval that fails or is killed before (1) leaves the previous outputs untouched (its
staging folder is removed by the next eval); one killed during (3) is finished by the
next eval or reader (``recover``), and meanwhile the manifest does not claim a complete
eval.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from rangebench import runio

STAGING = ".eval_staging"
COMMIT = "COMMIT"


def recover(run_dir: Path, discard: bool = True) -> str | None:
    """Finish a commit that was cut short, or (``discard``) remove a staging folder that
    never got to commit (a reader passes ``discard=False``: an eval may be writing it).
    Returns ``"finished"``, ``"discarded"`` or None (nothing done)."""
    staging = Path(run_dir) / STAGING
    if not staging.is_dir():
        return None
    marker = staging / COMMIT
    if marker.exists():
        try:
            names = json.loads(marker.read_text())["files"]
        except (OSError, ValueError, KeyError, TypeError):
            names = None
        if isinstance(names, list):
            _move(staging, Path(run_dir), names)
            shutil.rmtree(staging, ignore_errors=True)
            return "finished"
    if not discard:
        return None
    shutil.rmtree(staging, ignore_errors=True)
    return "discarded"


def new_staging(run_dir: Path) -> Path:
    """An empty staging folder (after finishing or discarding an earlier one)."""
    recover(run_dir)
    staging = Path(run_dir) / STAGING
    staging.mkdir(parents=True)
    return staging


def commit(run_dir: Path, staging: Path, manifest: str) -> list[str]:
    """Move every file of ``staging`` into ``run_dir``, ``manifest`` last (see the module
    docstring). Returns the names moved."""
    run_dir = Path(run_dir)
    names = sorted(p.name for p in staging.iterdir() if p.is_file() and p.name != COMMIT and p.name != manifest)
    if (staging / manifest).exists():
        names.append(manifest)
    runio.write_json_atomic(staging / COMMIT, {"files": names})
    old = run_dir / manifest
    if old.exists():
        try:
            doc = json.loads(old.read_text())
            if isinstance(doc, dict) and doc.get("complete"):
                runio.write_json_atomic(old, dict(doc, complete=False, committing=True))
        except (OSError, ValueError):
            pass  # an unreadable old manifest is replaced below anyway
    _move(staging, run_dir, names)
    shutil.rmtree(staging, ignore_errors=True)
    return names


def _rename(src: Path, dst: Path) -> None:
    os.replace(src, dst)


def _move(staging: Path, run_dir: Path, names: list[str]) -> None:
    for name in names:
        src = staging / name
        if src.exists():  # already moved when a cut-short commit is finished
            _rename(src, run_dir / name)
