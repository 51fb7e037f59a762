"""Row formats of run-folder files: COCO results rows (``detections.json``) and the binned
table as CSV (``metrics.csv``)."""

from __future__ import annotations

import csv
import io
import math
from typing import Iterable

import numpy as np

from rangebench.types import PoseDetections

METRICS_CSV_COLUMNS = ("bin", "lo_m", "hi_m", "series", "n_characters", "few_characters", "n_frames", "mean_distance_m",
                       "detection_rate", "detection_rate_ci", "visible_keypoints", "visible_keypoints_ci",
                       "n_with_keypoints", "oks_mean", "oks_ap", "oks_ap50", "intent_accuracy",
                       "intent_accuracy_ci", "n_intent", "c10_mean", "acc_at_c10_0.8", "coverage_c10_0.8",
                       "bin_unmatched_per_frame", "bin_precision", "n_intent_abstained", "intent_coverage",
                       "intent_accuracy_all_windows", "n_signallers", "n_signal_detected", "signal_detection_rate",
                       "signal_detection_rate_ci", "few_signallers", "n_nonsignallers", "n_false_signals",
                       "false_signal_rate", "false_signal_rate_ci", "few_nonsignallers")


def metrics_csv(table: list[dict]) -> str:
    """The binned table as CSV; each interval becomes ``<name>_lo`` / ``<name>_hi``."""
    header = []
    for c in METRICS_CSV_COLUMNS:
        header += [f"{c}_lo", f"{c}_hi"] if c.endswith("_ci") else [c]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for e in table:
        row = []
        for c in METRICS_CSV_COLUMNS:
            vals = e[c] if c.endswith("_ci") else [e.get(c)]
            row += ["" if v is None or (isinstance(v, float) and not math.isfinite(v)) else
                    (f"{v:.6g}" if isinstance(v, float) else v) for v in vals]
        w.writerow(row)
    return buf.getvalue()


def to_coco_results(frame_index: int, dets: PoseDetections) -> list[dict]:
    """COCO keypoint results rows of one frame: ``image_id`` (= frame index),
    ``category_id`` 1, ``bbox`` [x, y, w, h], ``score``, ``keypoints`` [x, y, conf] * 17,
    plus ``track_id`` (-1 untracked) and ``provenance`` (e.g. ``"tile:3+tile:4"``)."""
    rows = []
    for k in range(len(dets)):
        x0, y0, x1, y1 = (float(v) for v in dets.xyxy_px[k])
        kp = np.concatenate([dets.kpt_xy_px[k], dets.kpt_conf[k][:, None]], axis=1)
        rows.append({"image_id": int(frame_index), "category_id": 1,
                     "bbox": [round(x0, 2), round(y0, 2), round(x1 - x0, 2), round(y1 - y0, 2)],
                     "score": round(float(dets.score[k]), 5),
                     "keypoints": [round(float(v), 3) for v in kp.reshape(-1)],
                     "track_id": int(dets.track_id[k]), "provenance": dets.source[k]})
    return rows


def from_coco_results(rows: Iterable[dict]) -> dict[int, PoseDetections]:
    """Inverse of ``to_coco_results``: ``{frame_index: PoseDetections}`` (frames with no
    rows are absent)."""
    by_frame: dict[int, list[dict]] = {}
    for r in rows:
        by_frame.setdefault(int(r["image_id"]), []).append(r)
    out = {}
    for f, rs in sorted(by_frame.items()):
        b = np.array([r["bbox"] for r in rs], float).reshape(-1, 4)
        kp = np.array([r["keypoints"] for r in rs], float).reshape(-1, 17, 3)
        out[f] = PoseDetections(np.concatenate([b[:, :2], b[:, :2] + b[:, 2:]], axis=1),
                                np.array([r["score"] for r in rs], float), kp[:, :, :2], kp[:, :, 2],
                                np.array([r.get("track_id", -1) for r in rs], np.int64),
                                tuple(r.get("provenance", "") for r in rs))
    return out
