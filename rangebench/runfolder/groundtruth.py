"""The ground truth of a run (``ground_truth.json``, COCO keypoints) indexed by frame."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np


def is_visible(ann: dict) -> bool:
    """Whether an annotation shows any of its character. ``place`` keeps an annotation for
    a character that is inside the image but wholly hidden (behind a canopy): such a
    frame is not one "where the placement is visible" and must not count as a miss."""
    w, h = ann["bbox"][2], ann["bbox"][3]
    return float(ann.get("occluded_fraction", 0.0)) < 1.0 and w > 0 and h > 0


def annotation_series(ann: dict) -> str:
    """The series of a ground-truth annotation; runs made before series existed say only
    ``source`` (``avatar`` / ``cutout``)."""
    return ann.get("series") or ann.get("source", "avatar")


@dataclass
class GroundTruthSet:
    """COCO keypoint ground truth of a run, indexed by frame (= image id)."""

    images: list[dict]
    annotations: list[dict]
    by_frame: dict[int, list[int]] = field(default_factory=dict)

    def __post_init__(self):
        if not self.by_frame:
            by = defaultdict(list)
            for i, a in enumerate(self.annotations):
                if is_visible(a):
                    by[int(a["image_id"])].append(i)
            self.by_frame = dict(by)

    def frame_arrays(self, frame: int) -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
        """(annotation indices, xyxy (n, 4), keypoints (n, 17, 2), visibility (n, 17)) of a frame."""
        idx = self.by_frame.get(int(frame), [])
        anns = [self.annotations[i] for i in idx]
        xyxy = np.array([[a["bbox"][0], a["bbox"][1], a["bbox"][0] + a["bbox"][2], a["bbox"][1] + a["bbox"][3]]
                         for a in anns], float).reshape(-1, 4)
        kp = np.array([a["keypoints"] for a in anns], float).reshape(-1, 17, 3)
        return idx, xyxy, kp[:, :, :2], kp[:, :, 2].astype(np.int64)
