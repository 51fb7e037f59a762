"""The Resort protocol (the paper's real-person study): one subject per clip, one clip per
intent, the subject's distance sweeping the scene's range over the clip (walking away
from or toward the drone while the drone drifts). Clips are ``composite_<k>.mp4`` on one
global frame index. Eval follows the central person of each clip's first frame with the
paper's greedy tracker and scores each sequence by how long that track is alive, its
keypoints and its foot distance from geometry (no ground truth needed).

Scenes of the Resort world, or configs saying ``protocol: resort``, follow it.
Its options (``ResortOptions``, the ``place`` flags ``--intents`` / ``--seconds``) have
CPU-sized defaults: 3 intents x 8 s (the paper: 10 intents x 30 s at 4K; pass
``--intents 10 --seconds 30``). A shorter clip sweeps the same range faster.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from rangebench import camera
from rangebench.errors import RangebenchError, field_error
from rangebench.evaluate.matching import KPT_RANGE_MIN, iou_matrix, nanmean, visible_keypoints
from rangebench.place.motion_source import placement_intents
from rangebench.place.plan import PLAN_HEIGHT_M, facing_camera_yaw
from rangebench.protocols.base import (
    CharacterRow,
    FrameScorer,
    Job,
    PlacePlan,
    Protocol,
    Scored,
    SequenceSpan,
    SubjectScore,
    Tracked,
)
from rangebench.runfolder import annotation_series
from rangebench.track import CentralTracker, central_track
from rangebench.types import INTENTS, Placement, PoseDetections

NEAR_M, FAR_M = 5.0, 65.0  # the protocol's distance span


@dataclass(frozen=True)
class ResortOptions:
    """Resort's place options: ``intents`` clips, one per intent, each ``seconds`` long."""

    intents: int = field(default=3, metadata={"help": "Resort: number of intent clips, one per intent (paper: 10)."})
    seconds: float = field(default=8.0, metadata={"help": "Resort: clip length in seconds (paper: 30)."})

    def __post_init__(self):
        if not isinstance(self.intents, int) or self.intents < 1:  # the most: ``Resort.options`` (10 or 11)
            raise field_error("resort.intents", f"expected at least 1 clip, got {self.intents}")
        if not self.seconds > 0:
            raise field_error("resort.seconds", f"expected > 0, got {self.seconds}")


def subject_path(scene, n_frames: int, rng: np.random.Generator, away: bool) -> np.ndarray:
    """Per-frame ground anchors (n_frames, 3) of a subject crossing the scene's range along
    the drone's heading: on allowed ground, in full view at the clip's first and last frame."""
    cam = scene.camera
    p0, p1 = scene.poses[0], scene.poses[n_frames - 1]
    fwd = p0.R_world_from_cam[:, 2][:2]
    fwd = fwd / max(np.linalg.norm(fwd), 1e-9)
    side = np.array([fwd[1], -fwd[0]])
    lateral = float(rng.uniform(-1.5, 1.5))
    ds = np.linspace(NEAR_M, FAR_M, 241)
    pts = []
    for d in ds:
        g = camera.ground_point_at_slant_range(p0, float(d))
        pts.append(np.full(3, np.nan) if g is None else g + np.r_[side * lateral, 0.0])
    pts = np.array(pts)
    ok = np.isfinite(pts).all(axis=1)
    ids = np.full(len(pts), -1)
    ids[ok] = scene.ground_class_at_world(pts[ok])
    ok &= np.isin(ids, scene.allowed_ids)
    for pose in (p0, p1):
        for h in (0.0, PLAN_HEIGHT_M):
            pr = camera.project(cam, pose, np.where(ok[:, None], pts, 0.0) + [0, 0, h])
            ok &= pr.in_image
    if ok.sum() < 2:
        raise RangebenchError(f"scene {scene.name!r}: no placement-allowed ground ({', '.join(scene.allowed_classes)}) "
                              f"in view along the drone's heading between {NEAR_M:g} and {FAR_M:g} m")
    # the longest run of consecutive valid distances
    best, start = (0, 0), None
    for i, v in enumerate(np.r_[ok, False]):
        if v and start is None:
            start = i
        elif not v and start is not None:
            if i - start > best[1] - best[0]:
                best = (start, i)
            start = None
    a, b = pts[best[0]], pts[best[1] - 1]
    if not away:
        a, b = b, a
    u = np.linspace(0.0, 1.0, n_frames)[:, None]
    return a + (b - a) * u


def subject_intents(cfg, rng: np.random.Generator) -> list[str]:
    """The clips' intents, ``intents`` of them (Resort's options of ``cfg``), each once, in
    a seeded order: from the ten (and ``none`` with ``with_none``), or from those the
    ``--motions`` folder holds (its clips then drive the subject, as in Park)."""
    pool = placement_intents(cfg)
    want = Resort().options(cfg).intents
    if want > len(pool):
        where = f"the motion folder {cfg.motions} holds" if cfg.motions else "there are"
        held = f"{len(pool)} intent{'' if len(pool) == 1 else 's'} ({', '.join(pool)})"
        raise field_error("resort.intents", f"{where} {held}, {want} clips were asked for (one per intent)")
    return [pool[i] for i in rng.permutation(len(pool))[:want]]


def plan_subjects(cfg, scene) -> tuple[int, int, list]:
    """``(frames per clip, sequences per clip, [(Placement, path (n, 3))])`` from the seed."""
    n = int(round(Resort().options(cfg).seconds * scene.fps))
    if n > scene.n_frames:
        raise field_error("resort.seconds", f"the scene's clip has {scene.n_frames} frames "
                                            f"({scene.n_frames / scene.fps:g} s), {n} were asked for")
    L = cfg.sequence_length or scene.sequence_length
    per_clip = -(-n // L)
    rng = np.random.default_rng([cfg.seed, 0x5245534F])  # "RESO"
    intents = subject_intents(cfg, rng)
    plans = []
    for k, intent in enumerate(intents):
        path = subject_path(scene, n, rng, away=(k % 2 == 0))
        yaw = facing_camera_yaw(path[n // 2], scene.poses[n // 2].position_m)
        plans.append((Placement(k, "avatar", f"{intent}#{k}", intent, tuple(path[0]), yaw, k * per_clip, 0, n,
                                float(rng.uniform(1.6, 1.9))), path))
    return n, per_clip, plans


def _clip_job(k: int, n: int, per_clip: int, L: int, p: Placement, path: np.ndarray, n_clips: int) -> Job:
    return Job(k, f"clip_{k:04d}", f"clip {k + 1}/{n_clips} ({p.intent})", SequenceSpan(k, 0, n), [p],
               video=f"composite_{k}.mp4", frame_offset=k * n, first_sequence=k * per_clip, sequence_length=L,
               paths={p.character_id: path}, kind="clip")


def subjects_by_sequence(run) -> dict[int, tuple[int, str | None]]:
    """Sequence -> (character id, intent) of the clip's one subject: from the sequence's
    ground truth, else its clip in ``manifest.clips``, else the manifest's ``intent``."""
    clips = run.manifest.get("clips") or []
    out = {}
    for s, a, b in run.sequences:
        cid, intent = 0, run.manifest.get("intent")
        for k, c in enumerate(clips):
            off = int(c.get("frame_offset", 0))
            if off <= a < off + int(c.get("n_frames", 0)):
                cid, intent = int(c.get("character_id", k)), c.get("intent", intent)
        if run.gt is not None:
            ann = next((run.gt.annotations[i] for f in range(a, b) for i in run.gt.by_frame.get(f, [])), None)
            if ann is not None:
                cid, intent = int(ann.get("character_id", cid)), ann.get("intent", intent)
        out[s] = (cid, intent)
    return out


def subject_series(run) -> str:
    """The subject's series: what was placed when the run has ground truth (``avatar`` on
    rangebench's procedural footage), ``real`` when it has none (a user's raw footage:
    the person's pixels come from a camera)."""
    if run.gt is not None and run.gt.annotations:
        return annotation_series(run.gt.annotations[0])
    return "real"


def geometric_distances(run, dets_by_frame, track: dict[int, int | None]) -> dict[int, float]:
    """Slant range camera -> foot point of the tracked detection, by casting the foot
    pixel onto the ground plane with the run's camera model and pose."""
    if run.poses is None:
        raise RangebenchError(f"{run.path / 'poses.npz'}: camera poses not found (needed for per-frame distances)")
    out = {}
    for f, j in track.items():
        if j is None:
            continue
        hit = camera.pixel_to_ground(run.camera, run.poses[f], dets_by_frame[f].foot_px()[j][None])
        out[f] = float(hit.slant_range_m[0]) if hit.hit[0] else math.nan
    return out


def gt_distances(run, dets_by_frame, track: dict[int, int | None], frames: list[int]) -> dict[int, float] | None:
    """Ground-truth distance of the subject per frame (None without ground truth); with
    several characters in a frame, the one under the tracked box."""
    if run.gt is None:
        return None
    out = {}
    for f in frames:
        idx, xyxy, _, _ = run.gt.frame_arrays(f)
        if not idx:
            continue
        k = 0
        if track.get(f) is not None and len(idx) > 1:
            k = int(np.argmax(iou_matrix(dets_by_frame[f].xyxy_px[[track[f]]], xyxy)[0]))
        out[f] = float(run.gt.annotations[idx[k]].get("distance_m", math.nan))
    return out


def resort_rows(track_det: dict[int, int | None], dets_by_frame: dict[int, PoseDetections],
                sequences: Sequence[tuple[int, int, int]], frames: Sequence[int],
                distance_by_frame: dict[int, float], gt_distance_by_frame: dict[int, float] | None = None,
                intent: str | None = None, series: str = "real",
                subjects: dict[int, tuple[int, str | None]] | None = None) -> list[CharacterRow]:
    """One row per sequence of the central track (the paper's Resort protocol):
    ``detection_rate`` = fraction of evaluated frames where the track is alive,
    ``visible_keypoints`` over tracked frames, ``distance_m`` = mean per-frame foot
    distance from geometry over tracked frames (``gt_distance_m`` over all frames when
    ground truth exists). A sequence whose track is never alive has no geometric
    distance; it is binned by its GT distance when there is one (``distance_source``
    says which), so that misses are not dropped from the bins. ``sequences``:
    (index, frame_start, frame_stop);
    ``subjects``: sequence -> (character id, intent) of its clip's subject (default
    character 0 with ``intent``)."""
    fset = sorted(int(f) for f in frames)
    rows = []
    for s, a, b in sequences:
        fs = [f for f in fset if a <= f < b]
        if not fs:
            continue
        alive = [f for f in fs if track_det.get(f) is not None]
        kp = [float(visible_keypoints(dets_by_frame[f].kpt_conf[[track_det[f]]])[0]) for f in alive]
        dist = [distance_by_frame.get(f, math.nan) for f in alive]
        gd = [gt_distance_by_frame.get(f, math.nan) for f in fs] if gt_distance_by_frame else []
        cid, sub_intent = (subjects or {}).get(int(s), (0, intent))
        geo_m, gt_m = nanmean(dist), (nanmean(gd) if gd else math.nan)
        src = "geometry" if math.isfinite(geo_m) else ("ground_truth" if math.isfinite(gt_m) else None)
        rows.append({
            "sequence": int(s), "character_id": int(cid), "source": series, "intent": sub_intent,
            "n_frames": len(fs), "n_matched": len(alive), "detection_rate": len(alive) / len(fs),
            "visible_keypoints": nanmean(kp), "oks": math.nan,
            "n_frames_kpts8": int(np.sum(np.asarray(kp) >= KPT_RANGE_MIN)), "cluster_id": f"subject {cid}",
            "distance_m": geo_m if src == "geometry" else gt_m, "distance_source": src,
            "geometry_distance_m": geo_m,
            "distance_min_m": float(np.nanmin(dist)) if np.isfinite(dist).any() else math.nan,
            "distance_max_m": float(np.nanmax(dist)) if np.isfinite(dist).any() else math.nan,
            "gt_distance_m": gt_m,
            "ground_range_m": math.nan, "pixel_height": math.nan, "fits_in_tile_fraction": math.nan,
            "first_frame": fs[0], "last_frame": fs[-1],
            "intent_pred": None, "intent_abstained": False, "intent_pred_all_windows": None, "c10": math.nan,
            "n_intent_windows": 0, "n_intent_windows_answered": 0,
        })
    return rows


class Resort(Protocol):
    name = "resort"
    options_type = ResortOptions

    def applies_to(self, scene_config) -> bool:
        proc = getattr(scene_config, "procedural", None)
        return getattr(proc, "world", None) == "resort" or getattr(scene_config, "protocol", None) == "resort"

    def options(self, cfg) -> ResortOptions:
        """``ResortOptions`` of ``cfg``: at most one clip per intent (ten, eleven with ``none``)."""
        opts = super().options(cfg)
        most = len(INTENTS) + (1 if cfg.with_none else 0)
        if opts.intents > most:
            raise field_error("resort.intents", f"expected 1..{most}, got {opts.intents}")
        return opts

    def scene_frames(self, cfg, scene_config) -> int | None:
        return int(round(self.options(cfg).seconds * scene_config.fps))

    def plan(self, scene, cfg, cutouts: list[dict]) -> PlacePlan:
        """One clip per intent on one global frame index, the subject walking its path."""
        if cfg.range_m is not None:
            raise field_error("range_m", "applies to Park scenes (placed characters), not to Resort's walking subject")
        n, per_clip, subjects = plan_subjects(cfg, scene)
        L = cfg.sequence_length or scene.sequence_length
        jobs = [_clip_job(k, n, per_clip, L, p, path, len(subjects)) for k, (p, path) in enumerate(subjects)]
        spans = [SequenceSpan(s, s * L, min((s + 1) * L, n)) for s in range(per_clip)]
        sequences = [{"index": k * per_clip + s.index, "frame_start": k * n + s.frame_start,
                      "frame_stop": k * n + s.frame_stop, "clip": k} for k in range(len(subjects)) for s in spans]
        return PlacePlan(jobs, [p for p, _ in subjects], sequences, [i for _ in subjects for i in range(n)],
                         details={"n": n}, remux=False)

    def manifest_extra(self, plan: PlacePlan, annotations: list[dict]) -> dict:
        """``clips`` (file, frame offset, intent, direction, distance range) and ``intent``."""
        n = plan.details["n"]
        clips = []
        for k, p in enumerate(plan.placements):
            d = [a["distance_m"] for a in annotations if a["character_id"] == k]
            clips.append({"file": f"composite_{k}.mp4", "frame_offset": k * n, "n_frames": n, "intent": p.intent,
                          "character_id": k, "direction": "away" if k % 2 == 0 else "toward",
                          "distance_range_m": [min(d), max(d)] if d else None})
        return {"clips": clips, "intent": clips[0]["intent"] if len(clips) == 1 else None}

    def track(self, run, dets_by_frame: dict, stride: int, cached: bool) -> Tracked:
        """The paper's central-person greedy tracker per clip (pure numpy and deterministic:
        redone on cached detections). Track id 1 on the central track, -1 elsewhere."""
        out, track = dict(dets_by_frame), {}
        size = (run.camera.width_px, run.camera.height_px)
        for clip in run.clips:
            fs = sorted(f for f in dets_by_frame if clip.frame_offset <= f < clip.frame_offset + clip.n_frames)
            idx = central_track([dets_by_frame[f] for f in fs], size)
            for f, j in zip(fs, idx):
                track[f] = None if j is None else int(j)
                tid = np.full(len(dets_by_frame[f]), -1)
                if j is not None:
                    tid[j] = 1
                out[f] = dets_by_frame[f].with_track_ids(tid)
        return Tracked(out, "central-greedy", track)

    def rows(self, run, tracked: Tracked, frames: list[int], iou_min: float) -> Scored:
        """One row per sequence of the central track, distances from geometry."""
        dets, track = tracked.dets, tracked.track
        dist = geometric_distances(run, dets, track)
        subjects = subjects_by_sequence(run)
        rows = resort_rows(track, dets, run.sequences, frames, dist, gt_distances(run, dets, track, frames),
                           subjects=subjects, series=subject_series(run))
        per_char = {}
        for s, a, b in run.sequences:
            fs = [f for f in frames if a <= f < b]
            per_char[(s, subjects[s][0])] = (fs, [track.get(f) if track.get(f) is not None else -1 for f in fs])
        tracks = {"central_track": {str(f): track.get(f) for f in frames},
                  "distance_m": {str(f): v for f, v in dist.items()}}
        return Scored(rows, per_char, {}, tracks)

    def frame_scorer(self, run, iou_min: float) -> FrameScorer:
        """The clip's subject followed by the central-person tracker as the frames come (one
        tracker per clip): found where the track is alive, its live distance from the
        tracked detection's foot (else, with ground truth, from the annotated foot)."""
        subjects, size = subjects_by_sequence(run), (run.camera.width_px, run.camera.height_px)
        state: dict = {"clip": None, "tracker": None}

        def score(frame: int, dets: PoseDetections) -> list[SubjectScore]:
            clip = next((c for c in run.clips if c.frame_offset <= frame < c.frame_offset + c.n_frames), None)
            seq = next((s for s, a, b in run.sequences if a <= frame < b), None)
            if clip is None or seq is None:
                return []
            if state["clip"] is not clip:
                state["clip"], state["tracker"] = clip, CentralTracker(size)
            j = state["tracker"].update(dets)
            cid, intent = subjects[seq]
            ann = _subject_annotation(run, frame, cid)
            foot = None
            if j is not None:
                fx, fy = dets.foot_px()[j]
                foot = (float(fx), float(fy))
            elif ann is not None:
                b = ann["bbox"]
                fx, fy = ann.get("foot_px") or [b[0] + b[2] / 2, b[1] + b[3]]
                foot = (float(fx), float(fy))
            recorded = float(ann.get("distance_m", math.nan)) if ann is not None else math.nan
            return [SubjectScore(seq, cid, intent, -1 if j is None else int(j), foot, recorded)]

        return score


def _subject_annotation(run, frame: int, character_id: int) -> dict | None:
    """The ground-truth annotation of the subject in ``frame`` (None without one)."""
    if run.gt is None:
        return None
    return next((run.gt.annotations[i] for i in run.gt.by_frame.get(frame, [])
                 if int(run.gt.annotations[i].get("character_id", character_id)) == character_id), None)
