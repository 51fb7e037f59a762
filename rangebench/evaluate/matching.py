"""Matching detections to ground truth: IoU, optimal assignment, OKS."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from rangebench.boxes import box_iou
from rangebench.types import COCO_SIGMAS, KPT_CONF_VISIBLE

IOU_MATCH = 0.3  # the paper's Park threshold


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
