"""Instance segmentation with a user-supplied ultralytics model (``*-seg.pt``).

Kept in ``rangebench.detect`` beside the pose backends (``backend.py``); ultralytics is
imported nowhere else but ``rangebench.track.bytetrack`` (its ByteTrack). Used by user
footage (ground masks from a segmenter) and by cutout extraction (person masks).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rangebench.errors import file_error


class SegmentationModel:
    """An ultralytics segmentation model loaded from a local path (never downloaded).

    ``names``: class index -> name. ``masks(rgb)`` -> (masks (n, H, W) bool at the
    image's resolution, class ids (n,) int), largest instance first.
    """

    def __init__(self, path: str | Path, trust_model_code: bool = False):
        from rangebench.detect.weights import safe_checkpoint

        path = Path(path)
        if not path.exists():
            raise file_error(path, "segmentation model weights not found")
        checked = safe_checkpoint(path, trust_code=trust_model_code, what="segmentation model")
        from ultralytics import YOLO

        try:
            self._model = YOLO(str(checked))
        except Exception as e:  # a corrupt or non-ultralytics file
            raise file_error(path, f"not a loadable ultralytics model ({e.__class__.__name__}: {e})") from None
        task = getattr(self._model, "task", None)
        if task != "segment":
            raise file_error(path, f"is a {task or '?'} model, not a segmentation model")
        self.path = path
        self.names: dict[int, str] = {int(k): v for k, v in self._model.names.items()}

    def class_id(self, name: str, default: int = 0) -> int:
        return next((k for k, v in self.names.items() if v == name), default)

    def masks(self, rgb: np.ndarray, classes: list[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Instance masks of an RGB image (H, W, 3) uint8, largest first."""
        import cv2

        H, W = rgb.shape[:2]
        res = self._model.predict(np.ascontiguousarray(rgb[..., ::-1]), verbose=False, retina_masks=True,
                                  classes=classes)[0]
        if res.masks is None or not len(res.masks):
            return np.zeros((0, H, W), bool), np.zeros(0, np.int64)
        out = []
        for m in res.masks.data.cpu().numpy() > 0.5:
            if m.shape != (H, W):
                m = cv2.resize(m.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST) > 0
            out.append(m)
        masks = np.stack(out)
        cls = res.boxes.cls.cpu().numpy().astype(np.int64)
        order = np.argsort(-masks.reshape(len(masks), -1).sum(1), kind="stable")
        return masks[order], cls[order]
