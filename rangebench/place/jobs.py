"""What a protocol plans for ``place``: jobs (resumable units, each composited into its own
segment) and the plan of a run; ``render_job`` composites one (here or on a worker)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from rangebench import runio
from rangebench.place.placer import Placer
from rangebench.place.plan import SequenceSpan
from rangebench.types import Placement


@dataclass(frozen=True)
class Job:
    """One resumable unit of a placement run (plain data: a worker process can run it):
    the scene frames ``span`` composited with ``placements`` into the segment ``name``,
    which ends up in the run's video ``video``. ``frame_offset`` maps scene frames to the
    run's global frame index; a global frame's sequence is ``span.index``, or with
    ``sequence_length`` ``first_sequence + (frame - frame_offset) // sequence_length``
    (a clip of several sequences); ``paths`` per-character anchor paths (n, 3);
    ``label`` names the job in progress lines, ``kind`` + ``index`` as a unit of work."""

    index: int
    name: str
    label: str
    span: SequenceSpan
    placements: list[Placement]
    video: str = "composite.mp4"
    frame_offset: int = 0
    first_sequence: int = 0
    sequence_length: int | None = None
    paths: dict | None = None
    kind: str = "sequence"

    def sequence_of(self, frame: int) -> int:
        """The sequence of global frame ``frame``."""
        if self.sequence_length is None:
            return self.span.index
        return self.first_sequence + (frame - self.frame_offset) // self.sequence_length

    @property
    def n_frames(self) -> int:
        return self.span.frame_stop - self.span.frame_start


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


@dataclass
class PlacePlan:
    """A protocol's plan of a run: its ``jobs`` in order, the placements ``placements.json``
    lists, the ``sequences`` of the manifest, the scene frame under each global frame
    (``frame_to_scene``) and anything else the protocol keeps for its manifest fields.
    ``remux``: the segments of a video are remuxed into it (park); False: each job is a
    whole clip whose segment is renamed into its video (resort)."""

    jobs: list[Job]
    placements: list[Placement]
    sequences: list[dict]
    frame_to_scene: list[int]
    details: dict = field(default_factory=dict)
    remux: bool = True
