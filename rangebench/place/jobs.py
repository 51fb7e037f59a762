"""The jobs a protocol plans for ``place`` (``Job``, ``PlacePlan``: ``protocols.base``):
``render_job`` composites one (here or on a worker) into its own segment."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from rangebench import runio
from rangebench.place.placer import Placer
from rangebench.protocols.base import Job, PlacePlan
from rangebench.schedule import UnitFiles

# Job and PlacePlan: the contract's (protocols.base)
__all__ = ["Job", "PlacePlan", "job_done", "job_files", "render_job", "segment_files"]


def render_job(placer: Placer, job: Job, seg: Path, debug: Callable | None = None,
               progress_cb: Callable | None = None) -> None:
    """Composite ``job`` into ``seg/<name>.mp4``, then its ground-truth part
    ``seg/<name>.json`` (written last: it marks the job done)."""
    part = placer.render_sequence(job.span, job.placements, seg / f"{job.name}.mp4", debug=debug,
                                  progress_cb=progress_cb, frame_offset=job.frame_offset,
                                  sequence_of=job.sequence_of, paths=job.paths, video_name=job.video)
    runio.write_json_atomic(seg / f"{job.name}.json", part, indent=None)


def segment_files(seg: Path) -> UnitFiles:
    """The place segments as unit files: one job each, ``run.json`` recording the config
    they are composited from, the workers' pid markers in ``.running``."""
    return UnitFiles(Path(seg), running_name=".running", key_file="run.json")


def job_files(job: Job) -> tuple[str, str]:
    """A job's segment and its ground-truth part (both there: the job is done)."""
    return f"{job.name}.json", f"{job.name}.mp4"


def job_done(job: Job, seg: Path) -> bool:
    return segment_files(seg).finished(*job_files(job))
