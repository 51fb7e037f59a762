"""The placement run's Rerun recording (``place.rrd``), built on ``viz.recording``:
the composite clip, ground-truth boxes and keypoints (COCO skeleton), foot points with
their distances, the drone camera along its path and the characters' anchors in 3D."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rangebench.detect.tiling import tile_grid
from rangebench.viz.recording import open_recording


def write_place_recording(path: str | Path, cam, poses: list, fps: float, placements, gt_doc: dict,
                          videos: list[tuple[Path, int]]) -> Path:
    """Write ``path`` (atomically) for a finished placement run: ``poses`` one per global
    frame, ``videos`` [(mp4 path, global frame offset)] (one for park, one per resort clip)."""
    rec = open_recording(path, name=f"rangebench place {Path(path).parent.name}")
    try:
        n = len(poses)
        rec.log_camera_model(cam)
        rec.log_camera_path(poses, t_s=np.arange(n) / float(fps))
        anchors = np.array([p.anchor_world_m for p in placements], float).reshape(-1, 3)
        xy = np.concatenate([anchors[:, :2], np.array([p.position_m[:2] for p in poses])])
        center = xy.mean(axis=0)
        half = max(50.0, float(np.abs(xy - center).max()) + 20.0)
        step = 10.0 if half <= 200 else 50.0
        rec.log_ground(center, math.ceil(half / step) * step, step)
        by_seq: dict[int, list] = {}
        for p in placements:
            by_seq.setdefault(p.sequence, []).append(p)
        first_frame = {int(im["sequence"]): int(im["id"]) for im in reversed(gt_doc["images"])}
        for s, ps in sorted(by_seq.items()):
            rec.log_character_anchors([p.anchor_world_m for p in ps],
                                      [f"c{p.character_id} {p.series} {p.intent or 'static (no intent)'}" for p in ps],
                                      [p.series for p in ps], frame=first_frame.get(s, ps[0].frame_start))
        rec.log_tile_grid(tile_grid(cam.width_px, cam.height_px))  # the sweep's default tiles
        for video, offset in videos:
            rec.log_video_asset(video, frame_offset=offset)
        by_frame: dict[int, list[dict]] = {}
        for a in gt_doc["annotations"]:
            by_frame.setdefault(int(a["image_id"]), []).append(a)
        for im in gt_doc["images"]:
            f = int(im["id"])
            anns = by_frame.get(f, [])
            xyxy = [[a["bbox"][0], a["bbox"][1], a["bbox"][0] + a["bbox"][2], a["bbox"][1] + a["bbox"][3]] for a in anns]
            kp = np.array([a["keypoints"] for a in anns], float).reshape(-1, 17, 3)
            labels = [f"c{a['character_id']} {a.get('series', a['source'])} {a['distance_m']:.1f} m" for a in anns]
            rec.log_ground_truth(f, xyxy, kp[..., :2], kp[..., 2], labels, foot_px=[a["foot_px"] for a in anns])
            for a in anns:
                rec.log_scalar(f"frame/distance_m/c{a['character_id']}", a["distance_m"], frame=f)
        rec.close()
    except BaseException:
        rec.abort()
        raise
    return Path(path)
