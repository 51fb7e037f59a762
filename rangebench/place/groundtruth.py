"""Ground truth assembly: per-frame character instances -> COCO keypoints document."""

from __future__ import annotations

import numpy as np

from rangebench.types import COCO_KEYPOINTS, COCO_SKELETON, GroundTruthInstance

VIEW_FIELDS = ("series", "static", "view_elevation_deg", "source_view_elevation_deg")


def view_fields(placement, altitude_m: float, ground_range_m: float) -> dict:
    """The annotation's series and perspective fields: ``view_elevation_deg`` how far
    above the horizontal the camera is, seen from the foot point (90 = straight down);
    for a cutout also the source camera's (``source_view_elevation_deg``, 0 for an
    eye-level photo) and whether it is ``static``."""
    out = {"series": placement.series,
           "view_elevation_deg": float(np.degrees(np.arctan2(altitude_m, ground_range_m)))}
    if placement.source == "cutout":
        out["static"] = bool(placement.static)
        out["source_view_elevation_deg"] = placement.source_view_elevation_deg
    return out



def coco_category() -> dict:
    return {"id": 1, "name": "person", "supercategory": "person",
            "keypoints": list(COCO_KEYPOINTS), "skeleton": [list(s) for s in COCO_SKELETON]}


def image_entry(frame: int, sequence: int, width_px: int, height_px: int, video_name: str = "composite.mp4") -> dict:
    return {"id": int(frame), "file_name": f"{video_name}#{int(frame)}", "width": int(width_px),
            "height": int(height_px), "frame": int(frame), "sequence": int(sequence)}


def annotation(inst: GroundTruthInstance) -> dict:
    """One COCO keypoints annotation with rangebench's extra fields (``id`` set later)."""
    x0, y0, x1, y1 = inst.xyxy_px
    kp = []
    for (x, y), v in zip(inst.kpt_xy_px, inst.kpt_vis):
        kp += ([round(float(x), 2), round(float(y), 2), int(v)] if v > 0 else [0, 0, 0])
    w, h = x1 - x0, y1 - y0
    return {"image_id": int(inst.frame), "category_id": 1,
            "bbox": [round(x0, 2), round(y0, 2), round(w, 2), round(h, 2)],
            "area": round(float(inst.extra.get("area_px", w * h)), 2), "iscrowd": 0,
            "keypoints": kp, "num_keypoints": int(np.count_nonzero(inst.kpt_vis)),
            "character_id": int(inst.character_id), "sequence": int(inst.sequence), "source": inst.source,
            "intent": inst.intent, "distance_m": round(float(inst.distance_m), 4),
            "ground_range_m": round(float(inst.ground_range_m), 4), "altitude_m": round(float(inst.altitude_m), 4),
            "pixel_height": round(float(inst.pixel_height), 3),
            "occluded_fraction": round(float(inst.occluded_fraction), 4),
            "foot_px": [round(float(inst.foot_px[0]), 3), round(float(inst.foot_px[1]), 3)],
            **{k: (round(v, 3) if isinstance(v, float) else v) for k, v in inst.extra.items() if k in VIEW_FIELDS}}


def coco_document(images: list[dict], annotations: list[dict], info: dict | None = None) -> dict:
    """The whole ``ground_truth.json``: annotation ids numbered 1..n in order."""
    anns = [dict(a, id=i + 1) for i, a in enumerate(annotations)]
    return {"info": info or {}, "licenses": [], "images": images, "annotations": anns,
            "categories": [coco_category()]}
