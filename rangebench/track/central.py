"""The paper's Resort tracker: follow the central-most person through a clip."""

from __future__ import annotations

import numpy as np

from rangebench.types import PoseDetections


def _centres(xyxy: np.ndarray) -> np.ndarray:
    return (xyxy[:, :2] + xyxy[:, 2:]) / 2


def central_track(dets_per_frame: list[PoseDetections], image_size: tuple[int, int], *,
                  budget_factor: float = 3.0, floor_px: float = 60.0) -> list[int | None]:
    """Index of the tracked detection in each frame, ``None`` where the track is not alive.

    Starts from the detection whose box centre is nearest the image centre in frame 0 (or
    in the first frame that has any detection). Each later frame takes the detection whose
    centre is nearest the previous tracked box's centre, if it lies within
    ``max(budget_factor * previous box diagonal, floor_px)`` pixels; the budget scales with
    the box, so a subject walking toward or away from the drone is still followed. After a
    frame without a match the search continues from the last tracked box.
    ``image_size`` is (width, height) in pixels.
    """
    tracker = CentralTracker(image_size, budget_factor=budget_factor, floor_px=floor_px)
    return [tracker.update(dets) for dets in dets_per_frame]


class CentralTracker:
    """``central_track`` one frame at a time (a live replay feeds it frame by frame):
    ``update(dets)`` -> index of the tracked detection, None where the track is not alive."""

    def __init__(self, image_size: tuple[int, int], *, budget_factor: float = 3.0, floor_px: float = 60.0):
        self.w, self.h = image_size
        self.budget_factor, self.floor_px = budget_factor, floor_px
        self.prev: np.ndarray | None = None  # the last tracked box

    def update(self, dets: PoseDetections) -> int | None:
        if len(dets) == 0:
            return None
        c = _centres(dets.xyxy_px)
        if self.prev is None:
            k = int(np.argmin(np.hypot(c[:, 0] - self.w / 2, c[:, 1] - self.h / 2)))
        else:
            prev = self.prev
            pc = _centres(prev[None])[0]
            dist = np.hypot(c[:, 0] - pc[0], c[:, 1] - pc[1])
            budget = max(self.budget_factor * float(np.hypot(prev[2] - prev[0], prev[3] - prev[1])), self.floor_px)
            k = int(np.argmin(dist))
            if dist[k] > budget:
                return None
        self.prev = dets.xyxy_px[k].copy()
        return k
