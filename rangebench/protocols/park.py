"""The Park protocol (the paper's placement study): the clip cut into non-overlapping
sequences, each with characters placed on allowed ground across the distance bins;
eval tracks everyone with ByteTrack and scores each character against its ground truth
(IoU >= 0.3): detection rate over the frames where it is visible, visible keypoints.
The default protocol of every scene no other protocol claims."""

from __future__ import annotations

import numpy as np

from rangebench.errors import file_error
from rangebench.evaluate.metrics import match_frames, park_rows
from rangebench.place.config import placement_edges
from rangebench.place.motion_source import dealt_intents
from rangebench.place.plan import IntentDealer, PlanState, plan_sequence, sequence_spans
from rangebench.protocols import register
from rangebench.protocols.base import Job, PlacePlan, Protocol, Scored, SequenceSpan, Tracked
from rangebench.runfolder import GROUND_TRUTH
from rangebench.track import ByteTrackAdapter
from rangebench.types import Placement


def plan_placements(scene, cfg, spans: list[SequenceSpan], cutouts: list[dict]) -> list[list[Placement]]:
    """Placements of every sequence, drawn from ``cfg.seed`` alone."""
    rng = np.random.default_rng([cfg.seed, 0x504C4143])  # "PLAC": a stream of its own
    edges = placement_edges(cfg.range_m)
    state = PlanState(np.zeros(len(edges) - 1, np.int64))
    dealer = IntentDealer(rng, dealt_intents(cfg))
    return [plan_sequence(scene, s, cfg.characters, cfg.cutouts, cutouts, dealer, state, rng, edges) for s in spans]


def matched_by_character(gt, matches: dict, frames: list[int]) -> dict[tuple[int, int], tuple[list[int], list]]:
    """``(sequence, character_id)`` -> (frames where it is visible, its matched detection
    index in each, -1 none), the input of the intent classifier."""
    out: dict[tuple[int, int], tuple[list[int], list]] = {}
    for f in frames:
        m = matches[f]
        for ai, d in zip(m.ann_idx, m.det_idx):
            a = gt.annotations[ai]
            fs, idx = out.setdefault((int(a.get("sequence", 0)), int(a.get("character_id", 0))), ([], []))
            fs.append(f)
            idx.append(int(d))
    return out


class Park(Protocol):
    name = "park"
    default = True
    stratified_by_distance = True

    def scene_frames(self, cfg, scene_config) -> int | None:
        length = cfg.sequence_length or scene_config.sequence_length
        return cfg.sequences * length if cfg.sequences else None

    def plan(self, scene, cfg, cutouts: list[dict]) -> PlacePlan:
        spans = sequence_spans(scene.n_frames, cfg.sequence_length or scene.sequence_length, cfg.sequences)
        per_seq = plan_placements(scene, cfg, spans, cutouts)
        jobs = [Job(s.index, f"seq_{s.index:04d}", f"seq {s.index + 1}/{len(spans)}", s, ps)
                for s, ps in zip(spans, per_seq)]
        sequences = [{"index": s.index, "frame_start": s.frame_start, "frame_stop": s.frame_stop} for s in spans]
        return PlacePlan(jobs, [p for ps in per_seq for p in ps], sequences, list(range(spans[-1].frame_stop)))

    def check_run(self, run) -> None:
        if run.gt is None:
            raise file_error(run.path / GROUND_TRUTH, "ground truth not found (the park protocol needs it)")

    def track(self, run, dets_by_frame: dict, stride: int, cached: bool) -> Tracked:
        """ByteTrack over the evaluated frames of each clip (ids restart per clip); cached
        detections keep the track ids they were stored with."""
        if cached:
            return Tracked(dets_by_frame, None)
        out = dict(dets_by_frame)
        for clip in run.clips:
            tracker = ByteTrackAdapter(run.fps / stride)
            for f in sorted(f for f in dets_by_frame if clip.frame_offset <= f < clip.frame_offset + clip.n_frames):
                out[f] = tracker.update(dets_by_frame[f])
        return Tracked(out, "bytetrack")

    def rows(self, run, tracked: Tracked, frames: list[int], iou_min: float) -> Scored:
        """Every character of the ground truth matched (IoU) to the detections, one row per
        character per sequence."""
        self.check_run(run)
        dets = tracked.dets
        matches = match_frames(run.gt, dets, frames, iou_min)
        per_char = matched_by_character(run.gt, matches, frames)
        tracks = {"frames": {str(f): {str(int(tid)): i for i, tid in enumerate(dets[f].track_id) if tid >= 0}
                             for f in frames}}
        return Scored(park_rows(run.gt, dets, matches), per_char, matches, tracks)


register(Park())
