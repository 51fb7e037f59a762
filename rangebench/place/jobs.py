"""The jobs a protocol plans for ``place`` (``Job``, ``PlacePlan``: ``protocols.base``):
``render_job`` composites one (here or on a worker) into its own segment."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from rangebench import runio
from rangebench.place.placer import Placer
from rangebench.protocols.base import Job, PlacePlan

__all__ = ["Job", "PlacePlan", "job_done", "render_job"]  # Job and PlacePlan: the contract's (protocols.base)


def render_job(placer: Placer, job: Job, seg: Path, debug: Callable | None = None,
               progress_cb: Callable | None = None) -> None:
    """Composite ``job`` into ``seg/<name>.mp4``, then its ground-truth part
    ``seg/<name>.json`` (written last: it marks the job done)."""
    part = placer.render_sequence(job.span, job.placements, seg / f"{job.name}.mp4", debug=debug,
                                  progress_cb=progress_cb, frame_offset=job.frame_offset,
                                  sequence_of=job.sequence_of, paths=job.paths, video_name=job.video)
    runio.write_json_atomic(seg / f"{job.name}.json", part, indent=None)


def job_done(job: Job, seg: Path) -> bool:
    return (seg / f"{job.name}.json").exists() and (seg / f"{job.name}.mp4").exists()
