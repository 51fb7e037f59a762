"""The eval run's Rerun recording (``run.rrd``), built on ``viz.recording``."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from rangebench import progress
from rangebench.types import PoseDetections
from rangebench.viz.recording import DET, SOURCE_COLORS, VIDEO, Recording, default_blueprint, open_recording

log = logging.getLogger(__name__)

HOW_TO_READ = ("**The video:** green = ground truth, labelled `c<id> series distance · detected (score) or "
               "missed · predicted intent ✓/✗`; red = detections, labelled with their score; faint grid = the sweep's "
               "tiles. Hover a keypoint for its name.")
BAR_METRICS = ("detection_rate", "visible_keypoints", "oks_ap", "intent_accuracy")


def _log_world(rec: Recording, run) -> None:
    """Camera path, ground grid and the characters' anchors."""
    cam = run.camera
    rec.log_camera_model(cam)
    anchors = []
    if run.poses is not None:
        rec.log_camera_path(run.poses, t_s=run.t_s[: len(run.poses)] if run.t_s is not None else None)
    for p in run.placements:
        if "anchor_world_m" in p:
            anchors.append(p)
    pts = [np.asarray(p["anchor_world_m"], float) for p in anchors]
    cams = [p.position_m for p in run.poses] if run.poses is not None else []
    xy = np.array([q[:2] for q in pts + cams]) if (pts or cams) else np.zeros((1, 2))
    center = xy.mean(axis=0)
    half = max(50.0, float(np.abs(xy - center).max()) + 20.0)
    step = 10.0 if half <= 200 else 50.0
    half = math.ceil(half / step) * step
    rec.log_ground(center, half, step)
    # one anchor set per sequence, shown from the sequence's first frame
    by_seq: dict[int, list[dict]] = {}
    for p in anchors:
        by_seq.setdefault(int(p.get("sequence", 0)), []).append(p)
    for s, ps in sorted(by_seq.items()):
        first = min(int(p.get("frame_start", 0)) for p in ps)
        rec.log_character_anchors([p["anchor_world_m"] for p in ps],
                                  [f"c{p.get('character_id', i)} {p.get('series') or p.get('source', '')} {p.get('intent') or 'static (no intent)'}".strip()
                                   for i, p in enumerate(ps)],
                                  [p.get("series") or p.get("source", "avatar") for p in ps], frame=first)


def log_adaptive_layout(rec, frame: int, lay, width_px: int) -> None:
    """An adaptive layout on the image: tiles labelled ``tile:i b<band> x<scale>``, skipped
    foot rows as full-width boxes labelled with why (``above the horizon``, ...)."""
    labels = [f"tile:{i} b{int(b)} x{float(s):g}" for i, (b, s) in enumerate(zip(lay.tile_band, lay.tile_scale))]
    skipped = [[0, sk.row0, width_px, sk.row1] for sk in lay.skipped]
    rec.log_tile_layout(frame, lay.tiles, labels, skipped, [f"not swept: {sk.reason}" for sk in lay.skipped])


def _intent_label(row: dict | None) -> str:
    """``" · go away ✓"`` or ``" · dancing ✗ (is laughing)"`` for a classified character,
    ``" · static: no intent"`` for a one-photo cutout, ``" · intent abstained"`` for one the
    classifier's abstain rule did not answer."""
    if row and row.get("static"):
        return " · static: no intent"
    if row and row.get("intent_abstained"):
        return " · intent abstained"
    if not row or not row.get("intent_pred"):
        return ""
    ok = "✓" if row.get("intent_pred") == row.get("intent") else f"✗ (is {row.get('intent')})"
    return f" · {row['intent_pred']} {ok}"


def series_entity(series: str) -> str:
    """A series name as an entity path part: ``"real cutout"`` -> ``"real_cutout"``."""
    return series.replace(" ", "_")


def character_label(ann: dict, score: float | None, row: dict | None) -> str:
    """The one label drawn per character: ``"c3 avatar 42 m · detected 0.81 · go away ✓"``.
    ``score``: of the detection matched to it, NaN when it was missed, None when not known
    for this frame (left out). The score is repeated here because the matched box's own
    score label sits under this one."""
    head = f"c{ann.get('character_id', '?')} {ann.get('series') or ann.get('source', '')} {float(ann.get('distance_m', math.nan)):.0f} m"
    if score is None:
        found = ""
    else:
        found = f" · detected {score:.2f}" if np.isfinite(score) else " · missed"
    return head + found + _intent_label(row)


def write_eval_recording(path: str | Path, run, frames: list[int], dets_by_frame: dict[int, PoseDetections],
                         matches: dict, table: list[dict], summary: dict, tile_cfg, summary_text: str,
                         show_progress: bool = True, rows: list[dict] | None = None, layout_of=None) -> Path:
    """Write ``run.rrd``: composite video, camera + world, GT and detections per
    evaluated frame, per-frame and per-bin metrics, the summary and a default blueprint.

    ``rows`` (per character per sequence, from the evaluator): each character's predicted
    intent and c10 are shown in its ground-truth label and logged as ``intent/c10/c<id>``.
    ``layout_of(frame)``: the frame's adaptive ``TileLayout`` (tiles per frame, and the
    foot rows not swept with why); None: the uniform grid, static."""
    from rangebench.detect.tiling import tile_grid

    bars = [f"{m}/{series_entity(s)}" for m in BAR_METRICS for s in dict.fromkeys(e["series"] for e in table)]
    rec = open_recording(path, name=f"rangebench eval {run.path.name}", blueprint=default_blueprint(bars))
    try:
        multi = len(run.clips) > 1
        for k, clip in enumerate(run.clips):
            rec.log_video_asset(clip.path, frame_offset=clip.frame_offset,
                                entity=f"{VIDEO}_{k}" if multi else VIDEO, clear_after=multi)
        _log_world(rec, run)
        W, H = run.camera.width_px, run.camera.height_px
        if layout_of is None:
            rec.log_tile_grid(tile_grid(W, H, tile_cfg.tile_px, tile_cfg.overlap_px))
        intent_of = {(int(r["sequence"]), int(r["character_id"])): r for r in rows or [] if "character_id" in r}
        for (seq, cid), r in intent_of.items():
            c10 = r.get("c10")
            if r.get("intent_pred") and c10 is not None and np.isfinite(c10):
                rec.log_scalar(f"intent/c10/c{cid}", float(c10), frame=int(r.get("first_frame", 0)))
        with progress.task(f"rerun {Path(path).name}", len(frames), enabled=show_progress) as bar:
            for f in frames:
                if layout_of is not None:
                    log_adaptive_layout(rec, f, layout_of(f), W)
                d = dets_by_frame.get(f, PoseDetections.empty())
                rec.log_pose_detections(DET, f, d)
                m = matches.get(f)
                found = None if m is None else {int(ai): float(d.score[j]) for ai, j in zip(m.ann_idx, m.det_idx)
                                                if j >= 0}
                n_vis = n_match = 0
                if run.gt is not None:
                    idx, xyxy, kxy, vis = run.gt.frame_arrays(f)
                    anns = [run.gt.annotations[i] for i in idx]
                    labels = [character_label(a, None if found is None else found.get(int(i), math.nan),
                                              intent_of.get((int(a.get("sequence", 0)), int(a.get("character_id", -1)))))
                              for i, a in zip(idx, anns)]
                    feet = [a.get("foot_px", [(b[0] + b[2]) / 2, b[3]]) for a, b in zip(anns, xyxy)]
                    rec.log_ground_truth(f, xyxy, kxy, vis, labels, feet,
                                         keys=[f"c{a.get('character_id', i)}" for i, a in enumerate(anns)])
                    n_vis = len(idx)
                    if f in matches:
                        n_match = int((matches[f].det_idx >= 0).sum())
                rec.log_scalar("frame/n_detections", len(d), frame=f)
                if run.gt is not None:
                    rec.log_scalar("frame/n_visible_characters", n_vis, frame=f)
                    rec.log_scalar("frame/matched_fraction", n_match / n_vis if n_vis else math.nan, frame=f)
                bar.advance()
        for e in table:
            lo = e["lo_m"]
            for m in BAR_METRICS:
                v = e.get(m)
                if v is not None and np.isfinite(v):
                    rec.log_scalar(f"bins_by_range/{m}/{series_entity(e['series'])}", v, range_m=lo)
        for s in dict.fromkeys(e["series"] for e in table):
            es = [e for e in table if e["series"] == s]
            lo = np.array([e["lo_m"] for e in es])
            hi = np.array([e["hi_m"] for e in es])
            width = np.where(np.isfinite(hi), hi - lo, (hi[np.isfinite(hi)] - lo[np.isfinite(hi)])[-1:]
                             if np.isfinite(hi).any() else 10.0)
            for m in BAR_METRICS:
                vals = [e.get(m) if e.get(m) is not None else math.nan for e in es]
                rec.log_bar_chart(f"{m}/{series_entity(s)}", vals, lo, width, SOURCE_COLORS.get(s, (150, 150, 150)))
        rec.log_text("summary", summary_text + "\n\n" + HOW_TO_READ)
        rec.close()
    except BaseException:
        rec.abort()
        raise
    return Path(path)
