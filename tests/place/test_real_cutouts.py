"""Real-person cutouts: the shipped ones are whole people from packaged photos whose
checksums match, they are placed at the scale the geometry gives, they are excluded
from intent scoring with a stated reason, and the series and perspective fields say what
each result is."""

import hashlib
import importlib.metadata
import json
import math
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from rangebench import camera as geo
from rangebench.bodies.cutout import extract_photo_cutout, load_cutout
from rangebench.env import PROJECT_ROOT
from rangebench.errors import RangebenchError
from rangebench.types import INTENTS, Placement
from tests.helpers.cli import run_cli

SHIPPED = PROJECT_ROOT / "avatars" / "cutouts"
REAL = sorted(d for d in SHIPPED.iterdir() if (d / "meta.json").exists() and json.loads((d / "meta.json").read_text()).get("real"))


def test_at_least_two_real_cutouts_ship():
    assert len(REAL) >= 2  # the default placement draws 2 per sequence from these


@pytest.mark.parametrize("folder", REAL, ids=[d.name for d in REAL])
def test_shipped_real_cutout(folder):
    c = load_cutout(folder)
    assert c.real is True and c.static and c.n_frames == 1 and c.intent is None and c.series == "real cutout"
    assert c.source_view_elevation_deg == 0.0  # eye-level photo
    alpha = c.frames_rgba[0][..., 3]
    h, w = alpha.shape
    ys = np.nonzero(alpha >= 128)[0]
    assert ys.max() - ys.min() > 0.8 * h  # one whole standing person fills the crop's height
    kp = c.keypoints[0]
    inside = [conf > 0.3 and 0 <= x < w and 0 <= y < h and alpha[int(y), int(x)] >= 128 for x, y, conf in kp]
    assert sum(inside) >= 13, f"{sum(inside)} labelled keypoints inside the mask"
    # ankles near the bottom of the silhouette, head keypoints near the top
    assert kp[15:17, 1].min() > ys.min() + 0.8 * (ys.max() - ys.min())
    assert kp[0, 1] < ys.min() + 0.2 * (ys.max() - ys.min())
    # made by a detector: the precision it ran at and the CPU are recorded
    assert c.meta["pose_precision"].split()[0] in ("f32", "bf16") and c.meta["made_on_cpu"]
    prov = c.meta["provenance"]
    for key in ("package", "version", "file", "sha256", "licence"):
        assert isinstance(prov.get(key), str) and prov[key], key
    src = Path(importlib.metadata.distribution(prov["package"]).locate_file(prov["file"]))
    assert src.is_file(), f"{prov['package']} no longer ships {prov['file']}"
    assert hashlib.sha256(src.read_bytes()).hexdigest() == prov["sha256"]
    assert prov["package"] in c.meta["source"] and "real photograph" in c.meta["source"]


def test_photo_extraction_reproduces_a_shipped_cutout(tmp_path):
    """The shipped cutout is what the project's cutout maker makes from the packaged photo."""
    import sys

    sys.path.insert(0, str(PROJECT_ROOT / "scripts"))
    import make_real_cutouts as mk

    name = "real_bus_pedestrian_black_coat"
    p = mk.PEOPLE[name]
    r = extract_photo_cutout(mk.packaged_file(p["package"], p["file"]), tmp_path / name,
                             person_at_px=p["person_at_px"], height_m=p["height_m"], source="test", precision="f32")
    assert r["static"] and r["real"] and r["mask_method"] == "grabcut"
    mine, shipped = load_cutout(tmp_path / name), load_cutout(SHIPPED / name)
    assert mine.meta["pose_precision"].startswith("f32 ") and mine.meta["made_on_cpu"]
    # the shipped one was made at bf16 (AMX Xeon): its boxes, so the crop, move by a pixel or so
    # against f32 (measured on an AVX2 AMD EPYC: [181, 368, 385, 904] vs [181, 368, 385, 905])
    a_box, b_box = np.array(mine.meta["crop_xyxy_px"]), np.array(shipped.meta["crop_xyxy_px"])
    assert np.abs(a_box - b_box).max() <= 2, f"crop {a_box.tolist()} vs shipped {b_box.tolist()} (+-2 px)"
    shape = tuple(int(v) + 1 for v in np.maximum(a_box, b_box)[[3, 2]])
    a, b = _in_photo(mine, shape), _in_photo(shipped, shape)
    iou = (a & b).sum() / (a | b).sum()
    assert iou >= 0.98, f"mask IoU {iou:.4f} with the shipped cutout (>= 0.98)"  # measured 0.997
    kp_mine = mine.keypoints[0, :, :2] + a_box[:2]
    kp_shipped = shipped.keypoints[0, :, :2] + b_box[:2]
    assert np.abs(kp_mine - kp_shipped).max() < 1.0  # photo pixels; measured 0.82


def _in_photo(c, shape: tuple[int, int]) -> np.ndarray:
    """A cutout's mask (alpha >= 128) placed at its crop on a (H, W) canvas of photo pixels."""
    x0, y0, x1, y1 = c.meta["crop_xyxy_px"]
    canvas = np.zeros(shape, bool)
    canvas[y0:y1, x0:x1] = c.frames_rgba[0][..., 3] >= 128
    return canvas


def test_static_cutout_meta_rules(tmp_path):
    from rangebench.bodies.cutout import save_cutout

    f = [np.dstack([np.zeros((30, 10, 3), np.uint8), np.full((30, 10), 255, np.uint8)])]
    kp = np.zeros((1, 17, 3))
    base = {"height_m": 1.7, "fps": 1.0, "source": "test", "static": True, "real": True}
    with pytest.raises(RangebenchError, match="static cutout .* has no motion, so no intent"):
        save_cutout(tmp_path / "a", f, kp, dict(base, intent="go away"))
    save_cutout(tmp_path / "b", f, kp, dict(base, intent=None))
    assert load_cutout(tmp_path / "b").series == "real cutout"
    with pytest.raises(RangebenchError, match="a static cutout has one frame"):
        save_cutout(tmp_path / "c", f * 2, np.zeros((2, 17, 3)), dict(base, intent=None))
        load_cutout(tmp_path / "c")
    with pytest.raises(ValueError, match="intent must be one of"):
        Placement(0, "avatar", "m", None, (0, 0, 0), 0.0, 0, 0, 4)
    p = Placement(0, "cutout", "b", None, (0, 0, 0), 0.0, 0, 0, 4, series="real cutout", static=True)
    assert p.series == "real cutout" and Placement(1, "avatar", "m", "dancing", (0, 0, 0), 0.0, 0, 0, 4).series == "avatar"


def test_cli_photo_cutout_errors(tmp_path):
    img = tmp_path / "p.jpg"
    cv2.imwrite(str(img), np.zeros((64, 64, 3), np.uint8))
    r = run_cli("avatars", "cutout", img, "--intent", "go away", "--out", tmp_path / "o")
    assert r.returncode == 1 and "a photo has no motion, so no intent" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("avatars", "cutout", tmp_path / "none.png", "--out", tmp_path / "o")
    assert r.returncode == 1 and "none.png: image file not found" in r.stderr
    r = run_cli("avatars", "cutout", img, "--out", tmp_path / "o", "--person", "twelve")
    assert r.returncode == 1 and "--person: expected X,Y" in r.stderr
    r = run_cli("avatars", "cutout", img, "--out", tmp_path / "o")  # a black image: nobody in it
    assert r.returncode == 1 and "found no person" in r.stderr and not (tmp_path / "o").exists()


@pytest.mark.parametrize("distance_m", [8.0, 25.0, 60.0])
def test_real_cutout_pixel_height_at_known_distance(distance_m):
    """Level camera 1 m above the ground, person straight ahead: fx * height / distance."""
    from rangebench.place.blend import box_of
    from rangebench.place.characters import CutoutCharacter, CutoutFrames

    c = load_cutout(REAL[0])
    cam = geo.intrinsics(1920, 1080, hfov_deg=60)
    pose = geo.camera_pose([0.0, 0.0, 1.0], pitch_rad=0.0)  # looking along +y (north)
    p = Placement(0, "cutout", REAL[0].name, None, (0.0, distance_m, 0.0), 0.0, 0, 0, 10, c.height_m,
                  "real cutout", True, 0.0)
    layer = CutoutCharacter(p, CutoutFrames.from_cutout(c)).layer(3, cam, pose)
    box = box_of(layer.alpha, layer.viewport)
    expected = cam.fx * c.height_m / distance_m
    assert box[3] - box[1] == pytest.approx(expected, rel=0.03)
    assert box[3] == pytest.approx(pose_foot_v(cam, pose, distance_m), abs=1.5)  # feet on the anchor
    again = CutoutCharacter(p, CutoutFrames.from_cutout(c)).layer(97, cam, pose)
    assert np.array_equal(again.alpha, layer.alpha)  # static: the one frame repeats


def pose_foot_v(cam, pose, distance_m):
    return float(geo.project(cam, pose, np.array([[0.0, distance_m, 0.0]])).uv_px[0, 1])


def test_intent_scoring_skips_static_cutouts():
    from rangebench.evaluate.metrics import bin_table
    from rangebench.evaluate.report import static_footnote
    from rangebench.intent import load_classifier, sequence_intent
    from rangebench.intent.annotate import apply_intent
    from rangebench.types import INTENTS, STATIC_NOTE

    T = 90
    rng = np.random.default_rng(0)
    base = np.array([[50, 10], [52, 8], [48, 8], [54, 9], [46, 9], [58, 20], [42, 20], [62, 35], [38, 35],
                     [64, 50], [36, 50], [55, 55], [45, 55], [56, 75], [44, 75], [57, 95], [43, 95]], float)
    xy = base[None] + rng.normal(0, 0.5, (T, 17, 2))
    dets = {f: SimpleNamespace(kpt_xy_px=xy[f][None], kpt_conf=np.full((1, 17), 0.9)) for f in range(T)}
    rows = [
        {"sequence": 0, "character_id": 0, "source": "avatar", "intent": "dancing", "static": False,
         "distance_m": 15.0, "detection_rate": 1.0, "visible_keypoints": 17.0, "n_frames": T, "oks": math.nan,
         "intent_pred": None, "c10": math.nan, "n_intent_windows": 0},
        {"sequence": 0, "character_id": 1, "source": "real cutout", "intent": None, "static": True,
         "distance_m": 15.0, "detection_rate": 1.0, "visible_keypoints": 17.0, "n_frames": T, "oks": math.nan,
         "intent_pred": None, "c10": math.nan, "n_intent_windows": 0},
    ]
    frames = {(0, 0): (list(range(T)), [0] * T), (0, 1): (list(range(T)), [0] * T)}
    apply_intent(rows, load_classifier(None), sequence_intent, frames, dets)
    # a standing, barely moving skeleton: the shipped model's vote over all windows is under
    # its abstain rule's floor (the real-motion model's vote is "we have a deal", the
    # procedural-only one's "none"), so the row abstains and gives no intent
    assert rows[0]["intent_pred_all_windows"] in INTENTS + ("none",) and rows[0]["n_intent_windows"] > 0
    assert rows[0]["intent_pred"] is None and rows[0]["intent_abstained"] is True
    assert rows[1]["intent_pred"] is None and rows[1]["n_intent_windows"] == 0 and rows[1]["intent_note"] == STATIC_NOTE
    table, _ = bin_table(rows, np.array([0.0, 20.0]), np.random.default_rng(0), n_boot=50)
    by = {e["series"]: e for e in table}
    assert by["avatar"]["n_intent"] == 0 and by["avatar"]["n_intent_abstained"] == 1
    assert by["avatar"]["intent_coverage"] == 0.0 and by["real cutout"]["n_intent"] == 0
    assert math.isnan(by["real cutout"]["intent_coverage"]) and by["real cutout"]["n_intent_abstained"] == 0
    assert math.isnan(by["real cutout"]["intent_accuracy"])
    assert static_footnote(rows) == "real cutouts are static photos (no motion): not scored for intent"


def test_elevation_split_bins_rows_by_view_elevation():
    from rangebench.evaluate.metrics import elevation_split

    rows = []
    for i, (series, elev, rate) in enumerate([("avatar", 10, 1.0), ("real cutout", 12, 0.0), ("avatar", 30, 1.0),
                                              ("real cutout", 35, 1.0), ("avatar", 55, 0.5), ("real cutout", 15, 1.0)]):
        rows.append({"sequence": 0, "character_id": i, "source": series, "view_elevation_deg": float(elev),
                     "distance_m": 25.0, "detection_rate": rate, "visible_keypoints": 10.0, "n_frames": 10,
                     "oks": math.nan, "intent_pred": None, "c10": math.nan})
    split = elevation_split(rows, np.array([0.0, 50.0]), np.random.default_rng(0), n_boot=50)
    assert [s["elevation"] for s in split] == ["< 20 deg", "20-40 deg", "> 40 deg"]
    assert [s["n_rows"] for s in split] == [3, 2, 1]
    low = {e["series"]: e for e in split[0]["bins"]}
    assert low["real cutout"]["detection_rate"] == pytest.approx(0.5) and low["real cutout"]["n_characters"] == 2
    assert low["avatar"]["detection_rate"] == 1.0
    assert set(split[2]["series"]) == {"avatar"}


def test_resort_series_is_real_only_without_placed_subject():
    from rangebench.protocols.resort import subject_series as resort_series

    assert resort_series(SimpleNamespace(gt=None)) == "real"
    placed = SimpleNamespace(gt=SimpleNamespace(annotations=[{"source": "avatar", "series": "avatar"}]))
    assert resort_series(placed) == "avatar"
    old = SimpleNamespace(gt=SimpleNamespace(annotations=[{"source": "avatar"}]))
    assert resort_series(old) == "avatar"


def test_available_cutouts_by_kind():
    from rangebench.place.run import available_cutouts

    real = available_cutouts(kind="real")
    rendered = available_cutouts(kind="rendered")
    assert {c["name"] for c in real} == {d.name for d in REAL}
    assert all(c["static"] and c["intent"] is None and c["source_view_elevation_deg"] == 0.0 for c in real)
    assert rendered and all(c["series"] == "rendered cutout" and c["intent"] in INTENTS for c in rendered)
    assert len(available_cutouts()) == len(real) + len(rendered)
