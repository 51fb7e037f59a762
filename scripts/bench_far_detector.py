"""Did fine-tuning cost the model the people it found before? The people the COCO
yolo11n-pose finds at score >= 0.5 in ultralytics' bus.jpg and zidane.jpg (native size,
imgsz 640, torch) must still be found (IoU >= 0.5) by the fine-tuned model; prints one
JSON object with, per image, those people, how many each model finds, and all detections
of the fine-tuned model (spurious ones included).

    python scripts/bench_far_detector.py models/far/far-pose.pt
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    import cv2
    import numpy as np
    import ultralytics

    import rangebench  # noqa: F401
    from rangebench.boxes import box_iou
    from rangebench.detect import DetectorConfig, load_detector

    coco = load_detector(DetectorConfig(backend="torch"))
    far = load_detector(DetectorConfig(model=argv[0], backend="torch"))
    out = {}
    for name in ("bus.jpg", "zidane.jpg"):
        img = cv2.cvtColor(cv2.imread(str(Path(ultralytics.__file__).parent / "assets" / name)), cv2.COLOR_BGR2RGB)
        ref = coco.predict([img])[0]
        people = ref.xyxy_px[ref.score >= 0.5]
        got = far.predict([img])[0]
        iou = box_iou(people[:, None], got.xyxy_px[None]) if len(got) and len(people) else np.zeros((len(people), 0))
        found = int((iou.max(axis=1) >= 0.5).sum()) if iou.size else 0
        out[name] = {"people_coco_score_ge_0.5": len(people), "found_by_far": found,
                     "far_detections": len(got), "far_scores": [round(float(s), 2) for s in got.score],
                     "coco_detections": len(ref)}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
