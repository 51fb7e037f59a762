"""The Resort protocol: one subject per clip, one clip per intent, the subject's distance
sweeping the scene's range over the clip (walking away from or toward the drone while
the drone drifts). Clips are ``composite_<k>.mp4`` on one global frame index.

CPU-sized defaults: 3 intents x 8 s (the paper: 10 intents x 30 s at 4K; pass
``--intents 10 --seconds 30``). A shorter clip sweeps the same range faster.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import time
from pathlib import Path
from typing import Callable

import numpy as np

from rangebench import camera as geo
from rangebench import progress, runio
from rangebench import runfolder as rf
from rangebench.errors import RangebenchError
from rangebench.place.plan import PLAN_HEIGHT_M, SequenceSpan, _facing_camera_yaw
from rangebench.types import INTENTS, Placement

log = logging.getLogger(__name__)

NEAR_M, FAR_M = 5.0, 65.0  # the protocol's distance span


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
        g = geo.ground_point_at_slant_range(p0, float(d))
        pts.append(np.full(3, np.nan) if g is None else g + np.r_[side * lateral, 0.0])
    pts = np.array(pts)
    ok = np.isfinite(pts).all(axis=1)
    ids = np.full(len(pts), -1)
    ids[ok] = scene.ground_class_at_world(pts[ok])
    ok &= np.isin(ids, scene.allowed_ids)
    for pose in (p0, p1):
        for h in (0.0, PLAN_HEIGHT_M):
            pr = geo.project(cam, pose, np.where(ok[:, None], pts, 0.0) + [0, 0, h])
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


def plan_resort(cfg, scene) -> tuple[int, int, list]:
    """``(frames per clip, sequences per clip, [(Placement, path (n, 3))])`` from the seed."""
    n = int(round(cfg.resort_seconds * scene.fps))
    if n > scene.n_frames:
        raise RangebenchError(f"--seconds: the scene's clip has {scene.n_frames} frames ({scene.n_frames / scene.fps:g} s), "
                              f"{n} were asked for")
    L = cfg.sequence_length or scene.sequence_length
    per_clip = -(-n // L)
    rng = np.random.default_rng([cfg.seed, 0x5245534F])  # "RESO"
    intents = [INTENTS[i] for i in rng.permutation(len(INTENTS))[: cfg.resort_intents]]
    plans = []
    for k, intent in enumerate(intents):
        path = subject_path(scene, n, rng, away=(k % 2 == 0))
        yaw = _facing_camera_yaw(path[n // 2], scene.poses[n // 2].position_m)
        plans.append((Placement(k, "avatar", f"{intent}#{k}", intent, tuple(path[0]), yaw, k * per_clip, 0, n,
                                float(rng.uniform(1.6, 1.9))), path))
    return n, per_clip, plans


def run_resort(cfg, scene, folder: Path, plan, *, show_progress: bool = True,
               on_sequence_done: Callable[[int], None] | None = None, debug: Callable | None = None) -> dict:
    """Render one clip per intent (``plan`` from ``plan_resort``) into ``folder``; resumable per clip."""
    from rangebench.place.finish import finish_run
    from rangebench.place.placer import Placer

    n, per_clip, plans = plan
    L = cfg.sequence_length or scene.sequence_length
    seg = folder / rf.SEGMENTS
    placer = Placer(scene, cfg, [])
    t0 = time.perf_counter()
    rendered = 0
    try:
        with progress.task(f"place {scene.name}", total=len(plans) * n, enabled=show_progress) as bar:
            for k, (p, path) in enumerate(plans):
                part_path, video_path = seg / f"clip_{k:04d}.json", seg / f"clip_{k:04d}.mp4"
                if part_path.exists() and video_path.exists():
                    bar.skip(n)
                    continue
                bar.update(description=f"place {scene.name} clip {k + 1}/{len(plans)} ({p.intent})")
                part = placer.render_sequence(
                    SequenceSpan(k, 0, n), [p], video_path, debug=debug, progress_cb=bar.advance,
                    frame_offset=k * n, sequence_of=lambda g, k=k: k * per_clip + (g - k * n) // L,
                    paths={p.character_id: path}, video_name=f"composite_{k}.mp4")
                runio.write_json_atomic(part_path, part, indent=None)
                rendered += n
                if on_sequence_done is not None:
                    on_sequence_done(k)
    finally:
        placer.close()
    dt = time.perf_counter() - t0
    timings = {"render_s": round(dt, 3), "frames_rendered": rendered,
               "frames_per_s": round(rendered / dt, 3) if rendered and dt > 0 else None}
    parts = [json.loads((seg / f"clip_{k:04d}.json").read_text()) for k in range(len(plans))]
    clips = []
    for k, (p, _) in enumerate(plans):
        os.replace(seg / f"clip_{k:04d}.mp4", folder / f"composite_{k}.mp4")
        clips.append({"file": f"composite_{k}.mp4", "frame_offset": k * n, "n_frames": n, "intent": p.intent,
                      "character_id": k, "direction": "away" if k % 2 == 0 else "toward"})
    images = [im for q in parts for im in q["images"]]
    anns = [a for q in parts for a in q["annotations"]]
    spans = [SequenceSpan(s, s * L, min((s + 1) * L, n)) for s in range(per_clip)]
    sequences = [{"index": k * per_clip + s.index, "frame_start": k * n + s.frame_start,
                  "frame_stop": k * n + s.frame_stop, "clip": k} for k in range(len(plans)) for s in spans]
    d_range = [[min(a["distance_m"] for a in anns if a["character_id"] == k),
                max(a["distance_m"] for a in anns if a["character_id"] == k)] if any(
                    a["character_id"] == k for a in anns) else None for k in range(len(plans))]
    for c, r in zip(clips, d_range):
        c["distance_range_m"] = r
    frame_to_scene = [i for _ in plans for i in range(n)]
    summary = finish_run(folder, cfg, scene, "resort", frame_to_scene, images, anns, [p for p, _ in plans],
                            sequences, timings, extra={"clips": clips, "intent": clips[0]["intent"] if len(clips) == 1 else None},
                            videos=[(folder / c["file"], c["frame_offset"]) for c in clips])
    shutil.rmtree(seg, ignore_errors=True)
    return summary
