"""Shared test builders (moved out of the test modules, so no test imports another)."""

from __future__ import annotations

import numpy as np

from rangebench.detect import DetectorConfig, TileConfig
from rangebench.evaluate.pipeline import detections_to_coco, detector_key, store_detections
from rangebench.runfolder import load_run
from rangebench.types import PoseDetections

TILES = TileConfig(full_frame=False)


def det_from_gt(box, kpv, conf=0.9):
    kxy = np.asarray(kpv, float)[:, :2]
    return PoseDetections(np.array([box], float), np.array([0.8]), kxy[None], np.full((1, 17), conf))


def store_run_detections(run_dir, dets_by_frame, stride=1):
    run = load_run(run_dir)
    key = detector_key(DetectorConfig(), TILES, stride, run)
    store_detections(run_dir, detections_to_coco(dets_by_frame), key, "literal")
    return key

