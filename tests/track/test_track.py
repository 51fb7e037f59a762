"""ByteTrack adapter and the paper's central-person greedy tracker on literal boxes."""

import numpy as np
import pytest

from rangebench.track import ByteTrackAdapter, central_track
from rangebench.types import PoseDetections


def _frame(boxes, scores=None, kpt_tag=None):
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    n = len(boxes)
    tags = np.arange(n) if kpt_tag is None else np.asarray(kpt_tag, float)
    # keypoints carry a tag (1000 * person) so that we can see which person they belong to
    kp = np.stack([np.tile(b[:2], (17, 1)) + 1000 * t for b, t in zip(boxes, tags)]) if n else np.zeros((0, 17, 2))
    sc = np.full(n, 0.9) if scores is None else np.asarray(scores, float)
    return PoseDetections(boxes, sc, kp, np.full((n, 17), 0.8))


def test_bytetrack_keeps_keypoints_with_their_ids_when_order_changes():
    bt = ByteTrackAdapter(fps=30)
    ids_of_tag = {}
    for f in range(8):
        a = [100 + 4 * f, 100, 150 + 4 * f, 220]     # person 0 walks right
        b = [500 - 4 * f, 300, 540 - 4 * f, 400]     # person 1 walks left
        flip = f % 2 == 1                            # detection order changes every frame
        dets = _frame([b, a] if flip else [a, b], kpt_tag=[1, 0] if flip else [0, 1])
        out = bt.update(dets)
        assert len(out) == 2
        # boxes, scores and keypoints are the input's, untouched by the Kalman filter
        np.testing.assert_array_equal(out.xyxy_px, dets.xyxy_px)
        np.testing.assert_array_equal(out.kpt_xy_px, dets.kpt_xy_px)
        for k in range(2):
            tag = int(round((out.kpt_xy_px[k, 0, 0] - out.xyxy_px[k, 0]) / 1000))
            assert out.track_id[k] >= 1
            assert ids_of_tag.setdefault(tag, out.track_id[k]) == out.track_id[k]
    assert sorted(ids_of_tag.values()) == [1, 2]


def test_bytetrack_new_person_is_untracked_on_its_first_frame_and_low_scores_do_not_start_tracks():
    bt = ByteTrackAdapter(fps=30)
    bt.update(_frame([[0, 0, 50, 100]]))
    out = bt.update(_frame([[2, 0, 52, 100], [300, 300, 340, 380], [600, 0, 640, 90]], scores=[0.9, 0.9, 0.15]))
    assert out.track_id[0] == 1
    assert out.track_id[1] == -1 and out.track_id[2] == -1
    out = bt.update(_frame([[4, 0, 54, 100], [301, 300, 341, 380], [600, 0, 640, 90]], scores=[0.9, 0.9, 0.15]))
    assert out.track_id.tolist() == [1, 2, -1]
    with pytest.raises(ValueError, match="unknown ByteTrack"):
        ByteTrackAdapter(track_bufer=10)


def test_bytetrack_buffer_scales_with_fps():
    assert ByteTrackAdapter(fps=60).params["track_buffer"] == 60
    assert ByteTrackAdapter(fps=15, track_buffer=10).params["track_buffer"] == 5


def test_central_track_starts_central_and_follows_within_the_budget():
    size = (1000, 1000)
    frames = [
        _frame([[0, 0, 30, 40], [480, 470, 510, 530], [900, 900, 950, 990]]),  # central one: index 1
        _frame([[900, 900, 950, 990], [560, 470, 590, 530]]),   # moved 80 px: budget 3 * 67.1 = 201 px
        _frame([[560, 470, 590, 530], [760, 470, 790, 530]]),   # index 0 stays, distractor ignored
        _frame([[1000 - 30, 470, 1000, 530]]),                  # 410 px jump: beyond the budget
        _frame([]),                                             # nothing detected
        _frame([[620, 470, 650, 530]]),                         # 60 px from the last tracked box
    ]
    assert central_track(frames, size) == [1, 1, 0, None, None, 0]


def test_central_track_budget_is_three_diagonals_floored_at_60_px():
    size = (2000, 2000)
    # box 30x40 (diagonal 50): budget 150 px
    base = [985, 980, 1015, 1020]
    assert central_track([_frame([base]), _frame([np.add(base, [149, 0, 149, 0])])], size) == [0, 0]
    assert central_track([_frame([base]), _frame([np.add(base, [151, 0, 151, 0])])], size) == [0, None]
    # tiny box 6x8 (diagonal 10): 3 * 10 = 30 px, floored at 60 px
    tiny = [997, 996, 1003, 1004]
    assert central_track([_frame([tiny]), _frame([np.add(tiny, [59, 0, 59, 0])])], size) == [0, 0]
    assert central_track([_frame([tiny]), _frame([np.add(tiny, [61, 0, 61, 0])])], size) == [0, None]
    # custom factor and floor
    assert central_track([_frame([tiny]), _frame([np.add(tiny, [59, 0, 59, 0])])], size, floor_px=20) == [0, None]
    assert central_track([_frame([base]), _frame([np.add(base, [151, 0, 151, 0])])], size,
                         budget_factor=4.0) == [0, 0]


def test_central_track_starts_on_the_first_frame_with_a_detection():
    frames = [_frame([]), _frame([]), _frame([[10, 10, 20, 30], [400, 300, 420, 340]])]
    assert central_track(frames, (800, 600)) == [None, None, 1]
    assert central_track([], (800, 600)) == []
