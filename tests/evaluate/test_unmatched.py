"""Unmatched detections per frame and precision, binned by the detections' own foot range,
on literal detections seen from a literal camera pose."""

import math

import numpy as np
import pytest

from rangebench.binning import parse_bins
from rangebench.camera import camera_pose, intrinsics, project, slant_range_m
from rangebench.evaluate.unmatched import ground_range_fn, unmatched_table
from rangebench.types import PoseDetections

CAM = intrinsics(1920, 1080, hfov_deg=70.0)
POSE = camera_pose([0.0, 0.0, 5.0], pitch_rad=-0.2)  # 5 m up, looking north, horizon in view


def _det_with_foot_at(points_m):
    """Detections (no confident keypoints: the foot is the box's bottom centre) standing on
    the ground points (n, 3), and their true slant ranges."""
    uv = project(CAM, POSE, np.asarray(points_m, float)).uv_px
    boxes = np.c_[uv[:, 0] - 10, uv[:, 1] - 60, uv[:, 0] + 10, uv[:, 1]]
    n = len(boxes)
    return PoseDetections(boxes, np.full(n, 0.8), np.zeros((n, 17, 2)), np.zeros((n, 17))), \
        slant_range_m(POSE, np.asarray(points_m, float))


def test_unmatched_per_bin_and_overall():
    d0, r0 = _det_with_foot_at([[0, 30, 0], [2, 40, 0]])
    d1, r1 = _det_with_foot_at([[-3, 42, 0]])
    assert 30 < r0[0] < 40 and 40 < r0[1] < 50 and 40 < r1[0] < 50
    # frame 1 also has one detection whose foot is above the horizon: unbinned
    sky = PoseDetections(np.array([[900.0, 0.0, 920.0, 5.0]]), np.array([0.7]), np.zeros((1, 17, 2)),
                         np.zeros((1, 17)))
    dets = {0: d0, 1: PoseDetections.concat([d1, sky]), 2: PoseDetections.empty()}
    matched = {0: np.array([0]), 1: np.array([], np.int64)}
    edges = parse_bins("0,10,20,30,40,50,inf")
    poses = [POSE] * 3
    u = unmatched_table(dets, matched, [0, 1, 2], edges, ground_range_fn(CAM, poses),
                        np.random.default_rng(0), n_boot=200)
    by = {b["bin"]: b for b in u["bins"]}
    assert by["30-40"]["n_detections"] == 1 and by["30-40"]["n_matched"] == 1
    assert by["30-40"]["precision"] == 1.0 and by["30-40"]["unmatched_per_frame"] == 0.0
    assert by["40-50"]["n_unmatched"] == 2 and by["40-50"]["precision"] == 0.0
    assert by["40-50"]["unmatched_per_frame"] == pytest.approx(2 / 3)
    lo, hi = by["40-50"]["unmatched_per_frame_ci"]
    assert 0.0 <= lo <= 2 / 3 <= hi <= 4 / 3
    assert math.isnan(by["0-10"]["precision"]) and by["0-10"]["unmatched_per_frame"] == 0.0
    o = u["overall"]
    assert (o["n_detections"], o["n_matched"], o["n_unmatched"]) == (4, 1, 3)
    assert o["precision"] == 0.25 and o["unmatched_per_frame"] == pytest.approx(1.0)
    assert u["n_unbinned"] == 1 and u["n_frames"] == 3 and "foot point" in u["note"]


def test_without_poses_only_overall():
    d0, _ = _det_with_foot_at([[0, 30, 0], [2, 40, 0]])
    u = unmatched_table({0: d0}, {0: np.array([1])}, [0], parse_bins("10m"), None, np.random.default_rng(0))
    assert u["bins"] == [] and u["ranged"] is False and u["n_unbinned"] == 2
    assert u["overall"]["precision"] == 0.5 and u["overall"]["unmatched_per_frame"] == 1.0
