"""Matching detections to ground truth: IoU, optimal assignment, OKS."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from rangebench.boxes import box_iou
from rangebench.protocols.base import FrameMatch
from rangebench.runfolder import GroundTruthSet
from rangebench.types import COCO_SIGMAS, KPT_CONF_VISIBLE, PoseDetections

IOU_MATCH = 0.3  # the paper's Park threshold
KPT_RANGE_MIN = 8  # keypoints a detection needs to count as a pose (the keypoint range's level)


def iou_matrix(a_xyxy, b_xyxy) -> np.ndarray:
    """IoU of every box in ``a`` (n, 4) with every box in ``b`` (m, 4): (n, m).
    Degenerate (zero-area) boxes have IoU 0 with everything."""
    a = np.asarray(a_xyxy, float).reshape(-1, 4)
    b = np.asarray(b_xyxy, float).reshape(-1, 4)
    if not len(a) or not len(b):
        return np.zeros((len(a), len(b)))
    return box_iou(a[:, None, :], b[None, :, :])


def match_frame(gt_xyxy, det_xyxy, iou_min: float = IOU_MATCH) -> tuple[np.ndarray, np.ndarray]:
    """Optimal one-to-one assignment of detections to GT boxes maximising total IoU,
    keeping pairs with IoU >= ``iou_min``.

    Returns ``det_for_gt`` (n_gt,) detection index or -1, and ``iou`` (n_gt,) of the
    match (0 where unmatched).
    """
    iou = iou_matrix(gt_xyxy, det_xyxy)
    n_gt = iou.shape[0]
    det_for_gt = np.full(n_gt, -1, dtype=np.int64)
    best = np.zeros(n_gt)
    if iou.size == 0:
        return det_for_gt, best
    # Pairs under the threshold must never be chosen over leaving both unmatched, so
    # they get zero weight and are dropped after the assignment.
    w = np.where(iou >= iou_min, iou, 0.0)
    from scipy.optimize import linear_sum_assignment  # scipy.optimize takes 0.8 s to import: only when matching

    rows, cols = linear_sum_assignment(w, maximize=True)
    for r, c in zip(rows, cols):
        if iou[r, c] >= iou_min and w[r, c] > 0:
            det_for_gt[r] = c
            best[r] = iou[r, c]
    return det_for_gt, best


def oks(gt_kpt_xy_px, gt_vis, det_kpt_xy_px, area_px2: float, sigmas=COCO_SIGMAS) -> float:
    """COCO object keypoint similarity of one detection with one GT instance.

    ``gt_kpt_xy_px`` (17, 2), ``gt_vis`` (17,) COCO flags (only v > 0 count),
    ``det_kpt_xy_px`` (17, 2), ``area_px2`` the GT object area (COCO scale s^2).
    NaN when the GT has no labelled keypoint.
    """
    g = np.asarray(gt_kpt_xy_px, float)
    d = np.asarray(det_kpt_xy_px, float)
    v = np.asarray(gt_vis) > 0
    if not v.any():
        return float("nan")
    var = (2 * np.asarray(sigmas)) ** 2
    e = ((g - d) ** 2).sum(axis=1) / var / (float(area_px2) + np.spacing(1)) / 2
    return float(np.exp(-e[v]).mean())


def visible_keypoints(kpt_conf, threshold: float = KPT_CONF_VISIBLE) -> np.ndarray:
    """Number of keypoints with confidence > ``threshold`` per detection: (n, 17) -> (n,)."""
    return (np.asarray(kpt_conf, float).reshape(-1, 17) > threshold).sum(axis=1)


def nanmean(v) -> float:
    """Mean of the finite values of ``v``; NaN when there are none."""
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else math.nan


def match_frames(gt: GroundTruthSet, dets_by_frame: dict[int, PoseDetections], frames: Sequence[int],
                 iou_min: float = IOU_MATCH) -> dict[int, FrameMatch]:
    """Optimal IoU matching on every evaluated frame, with the OKS of each match."""
    out = {}
    for f in frames:
        idx, xyxy, kxy, vis = gt.frame_arrays(f)
        dets = dets_by_frame.get(int(f), PoseDetections.empty())
        det_for, iou = match_frame(xyxy, dets.xyxy_px, iou_min)
        ok = np.full(len(idx), np.nan)
        for j, d in enumerate(det_for):
            if d >= 0:
                box_area = (xyxy[j, 2] - xyxy[j, 0]) * (xyxy[j, 3] - xyxy[j, 1])
                area = float(gt.annotations[idx[j]].get("area") or box_area)
                ok[j] = oks(kxy[j], vis[j], dets.kpt_xy_px[d], area)
        out[int(f)] = FrameMatch(np.asarray(idx, np.int64), det_for, iou, ok)
    return out
