"""Evaluation on literal ground truth / detection sets: matching, rates, bins, intervals, COCO AP."""

import math

import numpy as np
import pytest

from rangebench.binning import assign_bins, bin_label, bootstrap_means, first_crossing, interval, parse_bins
from rangebench.errors import RangebenchError
from rangebench.evaluate.coco import oks_ap
from rangebench.evaluate.matching import iou_matrix, match_frame, oks, visible_keypoints
from rangebench.evaluate.metrics import GroundTruthSet, bin_table, match_frames
from rangebench.protocols.park import park_rows
from rangebench.protocols.resort import resort_rows
from rangebench.types import PoseDetections

# ----------------------------------------------------------------------------- IoU + matching

def test_iou_known_values():
    a = [[0, 0, 10, 10]]
    b = [[0, 0, 10, 10], [5, 0, 15, 10], [10, 10, 20, 20], [20, 20, 20, 30]]
    iou = iou_matrix(a, b)
    assert iou.shape == (1, 4)
    np.testing.assert_allclose(iou[0], [1.0, 50 / 150, 0.0, 0.0])  # touching corner and zero-area box: 0
    assert iou_matrix(np.zeros((0, 4)), b).shape == (0, 4)


def test_match_threshold_is_inclusive_and_drops_weak_pairs():
    gt = [[0, 0, 10, 10]]
    det_exact = [[0, 0, 10, 3]]  # a 10x3 strip inside the 10x10 box: 30 / 100 = 0.3
    d, iou = match_frame(gt, det_exact, 0.3)
    assert d[0] == 0 and iou[0] == pytest.approx(0.3)
    d, _ = match_frame(gt, [[0, 0, 10, 2.9]], 0.3)
    assert d[0] == -1


def test_optimal_assignment_beats_greedy():
    # Greedy by best IoU would give det0 to gt0 (0.8) and leave gt1 with nothing above
    # the threshold; the optimal assignment matches both.
    gt = np.array([[0, 0, 10, 10], [6, 0, 16, 10]], float)
    dets = np.array([[2, 0, 12, 10], [7, 0, 17, 10]], float)
    d, iou = match_frame(gt, dets, 0.3)
    assert list(d) == [0, 1]
    one_det = match_frame(gt, dets[:1], 0.3)[0]
    assert list(one_det) == [0, -1] or list(one_det) == [-1, 0]
    assert (one_det >= 0).sum() == 1


def test_no_detections_and_no_gt():
    d, iou = match_frame(np.zeros((0, 4)), [[0, 0, 1, 1]])
    assert d.shape == (0,)
    d, iou = match_frame([[0, 0, 1, 1]], np.zeros((0, 4)))
    assert list(d) == [-1] and list(iou) == [0.0]


def test_oks_perfect_and_shifted():
    rng = np.random.default_rng(1)
    g = rng.uniform(0, 100, (17, 2))
    vis = np.full(17, 2)
    assert oks(g, vis, g, 100 * 200) == pytest.approx(1.0)
    shifted = oks(g, vis, g + 5, 100 * 200)
    assert 0 < shifted < 1
    # the same pixel error hurts a smaller (farther) person more
    assert oks(g, vis, g + 5, 20 * 40) < shifted
    assert math.isnan(oks(g, np.zeros(17), g, 1.0))
    # an unlabelled keypoint's error does not count
    vis2 = vis.copy(); vis2[0] = 0
    far = g.copy(); far[0] += 500
    assert oks(g, vis2, far, 100 * 200) == pytest.approx(1.0)


def test_visible_keypoints_strictly_above_half():
    conf = np.array([[0.5] * 17, [0.51] * 10 + [0.1] * 7])
    assert list(visible_keypoints(conf)) == [0, 10]


# ----------------------------------------------------------------------------- bins

def test_parse_bins_10m_has_the_paper_tail():
    e = parse_bins("10m")
    assert list(e[:11]) == [0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100]
    assert list(e[11:14]) == [120, 150, 200] and math.isinf(e[-1])
    assert len(e) - 1 == 14
    assert list(parse_bins("0,25,50,100,200")) == [0, 25, 50, 100, 200]
    assert math.isinf(parse_bins("0,50,inf")[-1])
    assert [bin_label(0, 10), bin_label(200, math.inf)] == ["0-10", "200+"]
    for bad in ("abc", "10,5", "0", "-5,10", "0m"):
        with pytest.raises(RangebenchError, match="bins: "):
            parse_bins(bad)


def test_assign_bins_edges():
    e = parse_bins("0,25,50,100,200")
    assert list(assign_bins([0, 24.99, 25, 199.9, 200, -1, float("nan")], e)) == [0, 0, 1, 3, -1, -1, -1]
    assert list(assign_bins([250.0, 99.0, 100.0], parse_bins("10m"))) == [13, 9, 10]


def test_bootstrap_interval_properties():
    rng = np.random.default_rng(0)
    assert interval(bootstrap_means([0.7, 0.7, 0.7], rng)) == pytest.approx((0.7, 0.7))
    assert interval(bootstrap_means([0.4], rng)) == (0.4, 0.4)
    assert all(math.isnan(v) for v in interval(bootstrap_means([], rng)))
    vals = np.r_[np.zeros(10), np.ones(10)]
    lo, hi = interval(bootstrap_means(vals, np.random.default_rng(0), 4000))
    # binomial-like: sd of the mean = 0.5 / sqrt(20) = 0.112 -> about +-0.22
    assert 0.24 < lo < 0.33 and 0.67 < hi < 0.76
    # seeded: the same generator seed gives the same interval
    assert interval(bootstrap_means(vals, np.random.default_rng(5))) == interval(bootstrap_means(vals, np.random.default_rng(5)))


def test_first_crossing_interpolates():
    assert first_crossing([5, 15, 25], [1.0, 0.8, 0.2]) == pytest.approx(20.0)
    assert first_crossing([5, 15, np.nan, 35], [1.0, 0.6, np.nan, 0.4]) == pytest.approx(25.0)
    assert math.isnan(first_crossing([5, 15], [0.9, 0.6]))
    assert first_crossing([5, 15], [0.2, 0.1], lower_edge_m=0.0) == 0.0


# ----------------------------------------------------------------------------- per character, literal GT

def _ann(aid, frame, cid, xyxy, dist, source="avatar", seq=0, intent="dancing"):
    x0, y0, x1, y1 = xyxy
    kp = np.stack([np.linspace(x0 + 1, x1 - 1, 17), np.linspace(y0 + 1, y1 - 1, 17), np.full(17, 2)], 1)
    return {"id": aid, "image_id": frame, "category_id": 1, "bbox": [x0, y0, x1 - x0, y1 - y0],
            "area": (x1 - x0) * (y1 - y0), "iscrowd": 0, "keypoints": kp.ravel().tolist(), "num_keypoints": 17,
            "character_id": cid, "sequence": seq, "source": source, "intent": intent, "distance_m": dist}


def _det(boxes, nvis, gt_kpts=None):
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    n = len(boxes)
    kxy = np.zeros((n, 17, 2)) if gt_kpts is None else np.asarray(gt_kpts, float)
    conf = np.zeros((n, 17))
    for i, k in enumerate(nvis):
        conf[i, :k] = 0.9
    return PoseDetections(boxes, np.full(n, 0.8), kxy, conf)


@pytest.fixture
def literal_park():
    """Sequence 0, frames 0-3. Character 1 (avatar, 15 m): visible in all 4 frames,
    detected in frames 0, 1, 2 with 12, 14, 16 confident keypoints. Character 2
    (cutout, 65 m): visible in frames 0-3, detected only in frame 3 (5 keypoints), plus
    a detection in frame 1 that overlaps it at IoU < 0.3. Character 3 (avatar, 45 m):
    visible in frames 2-3 only, never detected. A false positive in frame 0."""
    b1, b2, b3 = (100, 100, 140, 200), (300, 300, 310, 325), (500, 100, 520, 150)
    anns, aid = [], 1
    for f in range(4):
        anns.append(_ann(aid, f, 1, b1, 15.0)); aid += 1
        anns.append(_ann(aid, f, 2, b2, 65.0, source="cutout")); aid += 1
        if f >= 2:
            anns.append(_ann(aid, f, 3, b3, 45.0)); aid += 1
    gt = GroundTruthSet([{"id": f, "width": 640, "height": 480} for f in range(4)], anns)
    dets = {
        0: _det([b1, (600, 400, 630, 470)], [12, 3]),
        1: _det([b1, (307, 300, 322, 325)], [14, 9]),  # IoU with b2: 3x25 / (250 + 375 - 75) = 0.136
        2: _det([b1], [16]),
        3: _det([b2], [5]),
    }
    return gt, dets


def test_park_rows_literal(literal_park):
    gt, dets = literal_park
    m = match_frames(gt, dets, range(4))
    rows = {r["character_id"]: r for r in park_rows(gt, dets, m)}
    assert rows[1]["n_frames"] == 4 and rows[1]["n_matched"] == 3
    assert rows[1]["detection_rate"] == pytest.approx(0.75)
    assert rows[1]["visible_keypoints"] == pytest.approx(14.0)
    assert rows[2]["detection_rate"] == pytest.approx(0.25) and rows[2]["visible_keypoints"] == pytest.approx(5.0)
    assert rows[2]["source"] == "cutout"
    assert rows[3]["n_frames"] == 2 and rows[3]["detection_rate"] == 0.0 and math.isnan(rows[3]["visible_keypoints"])
    assert rows[1]["distance_m"] == pytest.approx(15.0)
    # stride 2: only frames 0 and 2 are evaluated
    m2 = match_frames(gt, dets, [0, 2])
    rows2 = {r["character_id"]: r for r in park_rows(gt, dets, m2)}
    assert rows2[1]["n_frames"] == 2 and rows2[1]["detection_rate"] == 1.0
    assert rows2[2]["detection_rate"] == 0.0 and rows2[3]["n_frames"] == 1


def test_wholly_hidden_frames_are_not_counted_as_visible(literal_park):
    gt, dets = literal_park
    anns = [dict(a) for a in gt.annotations]
    for a in anns:  # character 1 hidden behind a canopy in frame 3 (a miss there before)
        if a["character_id"] == 1 and a["image_id"] == 3:
            a["occluded_fraction"] = 1.0
    gt2 = GroundTruthSet(gt.images, anns)
    rows = {r["character_id"]: r for r in park_rows(gt2, dets, match_frames(gt2, dets, range(4)))}
    assert rows[1]["n_frames"] == 3 and rows[1]["detection_rate"] == pytest.approx(1.0)


def test_bin_table_literal(literal_park):
    gt, dets = literal_park
    rows = park_rows(gt, dets, match_frames(gt, dets, range(4)))
    table, summary = bin_table(rows, parse_bins("10m"), np.random.default_rng(0), n_boot=200)
    by = {(e["bin"], e["series"]): e for e in table}
    assert by[("10-20", "avatar")]["n_characters"] == 1
    assert by[("10-20", "avatar")]["detection_rate"] == pytest.approx(0.75)
    # one character cannot show a spread: no interval, and the bin says so
    assert all(math.isnan(v) for v in by[("10-20", "avatar")]["detection_rate_ci"])
    assert by[("10-20", "avatar")]["few_characters"] is True and by[("0-10", "avatar")]["few_characters"] is False
    assert by[("40-50", "avatar")]["detection_rate"] == 0.0
    assert by[("60-70", "cutout")]["detection_rate"] == pytest.approx(0.25)
    assert by[("60-70", "cutout")]["visible_keypoints"] == pytest.approx(5.0)
    assert by[("0-10", "avatar")]["n_characters"] == 0 and math.isnan(by[("0-10", "avatar")]["detection_rate"])
    # avatar: 0.75 at 15 m, 0.0 at 45 m: two characters cannot place the D50, only bracket it
    av = summary["series"]["avatar"]
    assert av["d50_m"] is None and av["d50_ci_m"] == [None, None]
    assert av["d50_bracket_m"] == pytest.approx([15.0, 45.0]) and "between 15.0 m and 45.0 m" in av["d50_note"]
    # the deprecated bin-mean interpolation is still there for one release: 15 + 0.25/0.75 * 30 = 25 m
    assert av["drop_below_range_m"] == pytest.approx(25.0) and "use d50_m" in av["drop_below_range_deprecated"]
    # cutout: one character, already below 0.5: before the nearest character
    cut = summary["series"]["cutout"]
    assert cut["d50_m"] is None and cut["d50_bracket_m"] == [None, pytest.approx(65.0)]
    assert "already at the nearest character, at 65.0 m" in cut["d50_note"]
    assert summary["series"]["cutout"]["drop_below_range_m"] == pytest.approx(60.0)
    assert set(summary["series"]) == {"avatar", "cutout"}


def test_bin_table_bootstrap_interval_within_bin():
    rows = [{"source": "avatar", "distance_m": 12.0 + i * 0.1, "detection_rate": r, "visible_keypoints": 10.0,
             "n_frames": 10, "oks": 0.5, "intent": "dancing", "intent_pred": "dancing" if i % 2 else "go away",
             "c10": 0.9 if i < 2 else 0.5}
            for i, r in enumerate([1.0, 1.0, 0.0, 0.0])]
    table, _ = bin_table(rows, parse_bins("0,20"), np.random.default_rng(0), n_boot=500)
    e = table[0]
    assert e["detection_rate"] == 0.5 and e["n_characters"] == 4
    lo, hi = e["detection_rate_ci"]
    assert 0.0 <= lo < 0.5 < hi <= 1.0
    assert e["intent_accuracy"] == 0.5 and e["coverage_c10_0.8"] == 0.5
    assert e["acc_at_c10_0.8"] == 0.5  # i = 0 wrong, i = 1 right
    assert e["c10_mean"] == pytest.approx(0.7)


def test_resort_rows_literal():
    dets = {f: _det([(0, 0, 10, 20)], [f]) for f in range(6)}
    track = {0: 0, 1: 0, 2: None, 3: 0, 4: None, 5: None}
    dist = {f: 20.0 + f for f in range(6)}
    rows = resort_rows(track, dets, [(0, 0, 3), (1, 3, 6)], range(6), dist, {f: 30.0 for f in range(6)})
    assert [r["detection_rate"] for r in rows] == pytest.approx([2 / 3, 1 / 3])
    assert rows[0]["visible_keypoints"] == pytest.approx(0.5)  # frames 0, 1 -> 0 and 1 keypoints
    assert rows[0]["distance_m"] == pytest.approx(20.5) and rows[1]["distance_m"] == pytest.approx(23.0)
    assert rows[0]["gt_distance_m"] == 30.0 and rows[0]["source"] == "real"
    assert rows[0]["distance_source"] == "geometry"
    # a sequence the track never reaches is binned by its GT distance, not dropped
    dead = resort_rows({f: None for f in range(6)}, dets, [(0, 0, 6)], range(6), {}, {f: 30.0 for f in range(6)})
    assert dead[0]["detection_rate"] == 0.0 and dead[0]["distance_m"] == 30.0
    assert dead[0]["distance_source"] == "ground_truth" and math.isnan(dead[0]["geometry_distance_m"])
    assert math.isnan(resort_rows({0: None}, dets, [(0, 0, 1)], [0], {})[0]["distance_m"])


# ----------------------------------------------------------------------------- COCO OKS AP

def _coco_case():
    rng = np.random.default_rng(0)
    images = [{"id": i, "width": 640, "height": 480} for i in range(3)]
    anns, res = [], []
    for i in range(3):
        for k in range(2):
            x0, y0 = 50 + 200 * k, 60
            kp = np.stack([rng.uniform(x0, x0 + 60, 17), rng.uniform(y0, y0 + 150, 17)], 1)
            anns.append({"id": len(anns) + 1, "image_id": i, "category_id": 1, "bbox": [x0, y0, 60, 150],
                         "area": 9000, "iscrowd": 0, "num_keypoints": 17,
                         "keypoints": np.c_[kp, np.full(17, 2)].ravel().tolist()})
            res.append({"image_id": i, "category_id": 1, "bbox": [x0, y0, 60, 150], "score": 0.9,
                        "keypoints": np.c_[kp, np.ones(17)].ravel().tolist()})
    return images, anns, res


def test_oks_ap_perfect_shifted_missing():
    images, anns, res = _coco_case()
    assert oks_ap(images, anns, res)["ap"] == pytest.approx(1.0)
    shifted = [dict(r, keypoints=(np.array(r["keypoints"]).reshape(17, 3) + [6, 6, 0]).ravel().tolist()) for r in res]
    ap_s = oks_ap(images, anns, shifted)
    assert ap_s["ap50"] == pytest.approx(1.0) and ap_s["ap"] < 0.6
    assert oks_ap(images, anns, [])["ap"] == 0.0
    # half the people missed: recall 0.5 -> AP about 0.5
    assert oks_ap(images, anns, res[::2])["ap"] == pytest.approx(0.505, abs=0.01)


def test_oks_ap_subset_ignores_other_people():
    images, anns, res = _coco_case()
    # Scoring only the left person in each image: detections of the right people are
    # neither hits nor false positives, so AP stays 1.0; missing the left ones gives 0.
    left = [a["id"] for a in anns if a["bbox"][0] == 50]
    assert oks_ap(images, anns, res, keep_ann_ids=left)["ap"] == pytest.approx(1.0)
    assert oks_ap(images, anns, res[1::2], keep_ann_ids=left)["ap"] == 0.0
    assert oks_ap(images, anns, res, keep_ann_ids=[]) is None


def test_oks_ap_with_result_owners_matches_crowd_handling():
    images, anns, res = _coco_case()
    left = [a["id"] for a in anns if a["bbox"][0] == 50]
    owners = [a["id"] for a in anns]  # result k was matched to annotation k
    fast = oks_ap(images, anns, res, keep_ann_ids=left, result_owner=owners)
    assert fast["ap"] == pytest.approx(1.0) and fast["n_gt"] == 3
    # an unmatched (owner None) detection still counts as a false positive in the bin
    extra = res + [dict(res[0], bbox=[400, 300, 60, 150], score=0.95,
                        keypoints=(np.array(res[0]["keypoints"]).reshape(17, 3) + [350, 240, 0]).ravel().tolist())]
    ap_fp = oks_ap(images, anns, extra, keep_ann_ids=left, result_owner=owners + [None])
    assert ap_fp["ap"] < 1.0
    assert ap_fp["ap"] == pytest.approx(oks_ap(images, anns, extra, keep_ann_ids=left)["ap"])


def test_foot_px_confident_ankles_else_box_bottom():
    kxy = np.zeros((2, 17, 2))
    kxy[:, 15] = [10.0, 90.0]
    kxy[:, 16] = [30.0, 94.0]
    conf = np.zeros((2, 17))
    conf[0, [15, 16]] = 0.9
    d = PoseDetections(np.array([[0, 0, 40, 100], [100, 0, 140, 80]], float), np.ones(2), kxy, conf)
    assert d.foot_px().tolist() == [[20.0, 92.0], [120.0, 80.0]]
