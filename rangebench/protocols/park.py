"""The Park protocol (the paper's placement study): the clip cut into non-overlapping
sequences, each with characters placed on allowed ground across the distance bins;
eval tracks everyone with ByteTrack and scores each character against its ground truth
(IoU >= 0.3): detection rate over the frames where it is visible, visible keypoints.
The default protocol of every scene no other protocol claims."""

from __future__ import annotations

import math

import numpy as np

from rangebench.errors import file_error
from rangebench.evaluate.matching import (
    KPT_CONF_VISIBLE,
    KPT_RANGE_MIN,
    match_frame,
    match_frames,
    nanmean,
    visible_keypoints,
)
from rangebench.place.config import placement_edges
from rangebench.place.motion_source import dealt_intents
from rangebench.place.plan import IntentDealer, PlanState, plan_sequence, sequence_spans
from rangebench.protocols.base import (
    CharacterRow,
    FrameMatch,
    FrameScorer,
    Job,
    PlacePlan,
    Protocol,
    Scored,
    SequenceSpan,
    SubjectScore,
    Tracked,
)
from rangebench.runfolder import GROUND_TRUTH, GroundTruthSet, annotation_series
from rangebench.track import ByteTrackAdapter
from rangebench.types import Placement, PoseDetections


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


def park_rows(gt: GroundTruthSet, dets_by_frame: dict[int, PoseDetections],
              matches: dict[int, FrameMatch]) -> list[CharacterRow]:
    """One row per character per sequence over the evaluated frames where it is visible
    (has an annotation): ``detection_rate`` = matched / visible frames,
    ``visible_keypoints`` = mean number of keypoints with confidence > 0.5 over the
    matched frames (NaN if never matched), ``distance_m`` = mean GT slant range."""
    acc: dict[tuple[int, int], dict] = {}
    for f in sorted(matches):
        m = matches[f]
        dets = dets_by_frame.get(f, PoseDetections.empty())
        nvis = visible_keypoints(dets.kpt_conf, KPT_CONF_VISIBLE) if len(dets) else np.zeros(0)
        for j, ai in enumerate(m.ann_idx):
            a = gt.annotations[ai]
            key = (int(a.get("sequence", 0)), int(a.get("character_id", 0)))
            r = acc.setdefault(key, {"sequence": key[0], "character_id": key[1], "source": annotation_series(a),
                                     "intent": a.get("intent"), "static": bool(a.get("static", False)),
                                     "source_view_elevation_deg": a.get("source_view_elevation_deg"),
                                     "frames": [], "matched": [], "kpts": [], "elev": [],
                                     "dist": [], "ground": [], "height": [], "oks": []})
            r["frames"].append(f)
            d = int(m.det_idx[j])
            r["matched"].append(d >= 0)
            if d >= 0:
                r["kpts"].append(float(nvis[d]))
                r["oks"].append(float(m.oks[j]))
            r["dist"].append(float(a.get("distance_m", math.nan)))
            r["ground"].append(float(a.get("ground_range_m", math.nan)))
            r["height"].append(float(a.get("pixel_height", math.nan)))
            r["elev"].append(float(a.get("view_elevation_deg", math.nan)))
    rows = []
    for key in sorted(acc):
        r = acc[key]
        n = len(r["frames"])
        nm = int(np.sum(r["matched"]))
        rows.append({
            "sequence": r["sequence"], "character_id": r["character_id"], "source": r["source"],
            "intent": r["intent"], "n_frames": n, "n_matched": nm,
            "detection_rate": nm / n if n else math.nan,
            "visible_keypoints": nanmean(r["kpts"]),
            "n_frames_kpts8": int(np.sum(np.asarray(r["kpts"]) >= KPT_RANGE_MIN)),
            "oks": nanmean(r["oks"]),
            "distance_m": nanmean(r["dist"]),
            "distance_min_m": float(np.nanmin(r["dist"])) if n and np.isfinite(r["dist"]).any() else math.nan,
            "distance_max_m": float(np.nanmax(r["dist"])) if n and np.isfinite(r["dist"]).any() else math.nan,
            "ground_range_m": nanmean(r["ground"]),
            "pixel_height": nanmean(r["height"]),
            "fits_in_tile_fraction": math.nan,  # eval fills it against the swept layout (evaluate.tile_fit)
            "view_elevation_deg": nanmean(r["elev"]), "source_view_elevation_deg": r["source_view_elevation_deg"],
            "static": r["static"],
            "first_frame": int(r["frames"][0]), "last_frame": int(r["frames"][-1]),
            "intent_pred": None, "intent_abstained": False, "intent_pred_all_windows": None, "c10": math.nan,
            "n_intent_windows": 0, "n_intent_windows_answered": 0,
        })
    return rows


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

    def frame_scorer(self, run, iou_min: float) -> FrameScorer:
        """Every ground-truth character of the frame matched (IoU) to its detections; its
        live distance from its annotated foot pixel. A run without ground truth has no
        subjects (replay then gives the detections' distances only)."""
        if run.gt is None:
            return lambda frame, dets: []
        return lambda frame, dets: frame_subjects(run.gt, frame, dets, iou_min)


def frame_subjects(gt: GroundTruthSet, frame: int, dets: PoseDetections, iou_min: float) -> list[SubjectScore]:
    """The characters annotated in ``frame`` (``GroundTruthSet.by_frame`` order), each with
    its matched detection; the foot pixel is the annotation's (else its box's bottom centre)."""
    idx, xyxy, _, _ = gt.frame_arrays(frame)
    det_for, _ = match_frame(xyxy, dets.xyxy_px, iou_min)
    out = []
    for j, k in enumerate(idx):
        a, b = gt.annotations[k], xyxy[j]
        foot = a.get("foot_px") or [(b[0] + b[2]) / 2, b[3]]
        out.append(SubjectScore(int(a.get("sequence", 0)), int(a.get("character_id", 0)), a.get("intent"),
                                int(det_for[j]), (float(foot[0]), float(foot[1])),
                                float(a.get("distance_m", math.nan))))
    return out
