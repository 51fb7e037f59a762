"""Unmatched detections (false positives) per distance bin and overall.

A detection is *unmatched* when the frame's optimal IoU assignment (``match_frames``)
gives it to no ground-truth character. That counts spurious detections and also people
who were already in the footage (they have no ground truth). Each detection is binned
by the slant range of its own foot point (``PoseDetections.foot_px``) cast onto the
ground plane with the run's camera and pose, so matched and unmatched detections are
binned alike; a foot point above the horizon (or a run without poses) is unbinned and
counts in the overall numbers only.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from rangebench.binning import assign_bins, bin_label, interval
from rangebench.evaluate.matching import KPT_CONF_VISIBLE
from rangebench.types import PoseDetections

RangeFn = Callable[[int, np.ndarray], np.ndarray]  # (frame, foot_px (n, 2)) -> slant range (n,) m, NaN: none

NOTE = ("unmatched = detections that the IoU >= {iou:g} assignment gives to no placed character (spurious "
        "detections, and people already in the footage); binned by the slant range of the detection's own foot "
        "point on the ground plane; precision = matched / all detections; intervals: bootstrap over frames")


def ground_range_fn(cam, poses) -> RangeFn | None:
    """``RangeFn`` from a camera model and per-frame poses (None without poses)."""
    if poses is None:
        return None
    from rangebench.camera import pixel_to_ground

    def fn(frame: int, foot_px: np.ndarray) -> np.ndarray:
        if not len(foot_px):
            return np.zeros(0)
        hit = pixel_to_ground(cam, poses[frame], foot_px)
        return np.where(hit.hit, hit.slant_range_m, np.nan)

    return fn


def frame_counts(dets_by_frame: dict[int, PoseDetections], matched_by_frame: dict[int, np.ndarray],
                 frames: Sequence[int], edges: np.ndarray,
                 range_fn: RangeFn | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per evaluated frame: matched and unmatched detections per bin (F, k) and overall (F,).
    ``matched_by_frame``: frame -> indices of its matched detections."""
    k = len(edges) - 1
    m_bin, u_bin = np.zeros((len(frames), k), np.int64), np.zeros((len(frames), k), np.int64)
    m_all, u_all = np.zeros(len(frames), np.int64), np.zeros(len(frames), np.int64)
    for t, f in enumerate(frames):
        d = dets_by_frame.get(int(f), PoseDetections.empty())
        if not len(d):
            continue
        matched = np.zeros(len(d), bool)
        matched[np.asarray(matched_by_frame.get(int(f), []), np.int64)] = True
        m_all[t], u_all[t] = int(matched.sum()), int((~matched).sum())
        if range_fn is None:
            continue
        b = assign_bins(range_fn(int(f), d.foot_px(KPT_CONF_VISIBLE)), edges)
        inb = b >= 0
        np.add.at(m_bin[t], b[inb & matched], 1)
        np.add.at(u_bin[t], b[inb & ~matched], 1)
    return m_bin, u_bin, m_all, u_all


def _stats(m: np.ndarray, u: np.ndarray, n_frames: int, boot_idx: np.ndarray) -> dict:
    """Counts (F,) of one bin (or overall) -> the reported numbers with frame-bootstrap intervals."""
    nm, nu = int(m.sum()), int(u.sum())
    n = nm + nu
    with np.errstate(invalid="ignore", divide="ignore"):
        bm, bu = m[boot_idx].sum(axis=1), u[boot_idx].sum(axis=1)
        bprec = np.where(bm + bu > 0, bm / (bm + bu), np.nan)
    return {"n_detections": n, "n_matched": nm, "n_unmatched": nu,
            "unmatched_per_frame": nu / n_frames if n_frames else math.nan,
            "unmatched_per_frame_ci": list(interval(bu / n_frames)) if n_frames else [math.nan, math.nan],
            "precision": nm / n if n else math.nan,
            "precision_ci": list(interval(bprec)) if n else [math.nan, math.nan]}


def unmatched_table(dets_by_frame: dict[int, PoseDetections], matched_by_frame: dict[int, np.ndarray],
                    frames: Sequence[int], edges: np.ndarray, range_fn: RangeFn | None,
                    rng: np.random.Generator, n_boot: int = 1000, iou_min: float = 0.3) -> dict:
    """Unmatched detections per frame and precision, per bin of the detections' own foot
    range and overall, with 95% bootstrap intervals (frames resampled).

    Returns ``{"note", "n_frames", "overall": {...}, "bins": [{"bin", "lo_m", "hi_m", ...}],
    "n_unbinned"}``; each entry: ``n_detections``, ``n_matched``, ``n_unmatched``,
    ``unmatched_per_frame`` (+ ``_ci``), ``precision`` (+ ``_ci``; NaN without detections).
    """
    frames = [int(f) for f in frames]
    m_bin, u_bin, m_all, u_all = frame_counts(dets_by_frame, matched_by_frame, frames, edges, range_fn)
    n_frames = len(frames)
    boot_idx = rng.integers(0, max(n_frames, 1), size=(n_boot, n_frames))
    bins = []
    for b in range(len(edges) - 1 if range_fn is not None else 0):  # no poses: no ranges, overall only
        lo, hi = float(edges[b]), float(edges[b + 1])
        bins.append({"bin": bin_label(lo, hi), "lo_m": lo, "hi_m": hi,
                     **_stats(m_bin[:, b], u_bin[:, b], n_frames, boot_idx)})
    overall = _stats(m_all, u_all, n_frames, boot_idx)
    n_binned = int(m_bin.sum() + u_bin.sum())
    return {"note": NOTE.format(iou=iou_min), "n_frames": n_frames, "ranged": range_fn is not None,
            "overall": overall, "bins": bins, "n_unbinned": overall["n_detections"] - n_binned}


def matched_detections(matches: dict) -> dict[int, np.ndarray]:
    """frame -> indices of the detections matched to a character (from ``match_frames``)."""
    return {int(f): m.det_idx[m.det_idx >= 0] for f, m in matches.items()}
