"""Did fine-tuning cost the model the people it found before? The people the COCO
yolo11n-pose finds at score >= 0.5 in ultralytics' bus.jpg and zidane.jpg and in
matplotlib's grace_hopper.jpg portrait (native size, imgsz 640, torch) must still be found
(IoU >= 0.5) by the fine-tuned model at its operating threshold; prints one JSON object
with, per image, those people, how many each model finds, and all detections of the
fine-tuned model (spurious ones included).

    python scripts/bench_far_detector.py far    # or models/far/far-pose.pt
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    import cv2
    import matplotlib
    import numpy as np
    import ultralytics

    import rangebench  # noqa: F401
    from rangebench.boxes import box_iou
    from rangebench.detect import DetectorConfig, load_detector
    from rangebench.detect.backend import operating_conf

    coco = load_detector(DetectorConfig(backend="torch"))
    far = load_detector(DetectorConfig(model=argv[0], backend="torch", conf=operating_conf(argv[0])))
    assets = Path(ultralytics.__file__).parent / "assets"
    images = {"bus.jpg": assets / "bus.jpg", "zidane.jpg": assets / "zidane.jpg",
              "grace_hopper.jpg": Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"}
    out = {"model": argv[0], "conf": far.cfg.conf}
    for name, path in images.items():
        img = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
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
