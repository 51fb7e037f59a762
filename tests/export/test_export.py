"""`rangebench export`: crops of a literal run as an ultralytics pose dataset and COCO JSON
(docs/export.md): labels read back equal the ground truth, flip_idx swaps left and right,
options select what they say, output is whole or absent."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rangebench.errors import RangebenchError
from rangebench.export import FLIP_IDX, ExportConfig, Instance, export_runs, read_data_yaml, read_yolo_labels
from rangebench.export import dataset as D
from rangebench.poseset import flip_instance
from rangebench.types import COCO_KEYPOINTS
from tests.helpers.cli import run_cli
from tests.helpers.evalscene import build_run


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    path = tmp_path_factory.mktemp("export") / "run"
    facts = build_run(path, n_frames=3)
    return path, facts


def _gt_of(facts, frame: int, cid: int):
    box = np.array(facts["box"][(frame, cid)])
    return box, np.asarray(facts["kpts"][(frame, cid)], float)


def _record(out: Path) -> dict:
    return json.loads((out / "export.json").read_text())


def test_whole_frames_round_trip_within_half_a_pixel(run, tmp_path):
    path, facts = run
    out = tmp_path / "ds"
    r = export_runs([path], out, ExportConfig(tile_px=0, negatives=0, val_fraction=0))
    assert r["counts"]["train"]["images"] == 3 and r["counts"]["train"]["instances"] == 6
    rec = _record(out)
    for img in rec["images"]:
        labels = read_yolo_labels(out / img["file"].replace("images", "labels").replace(".jpg", ".txt"), 640, 384)
        assert len(labels) == 2
        for inst, cid in zip(labels, (1, 2)):  # annotations in ground-truth order: near (1), far (2)
            box, kp = _gt_of(facts, img["frame"], cid)
            assert np.abs(inst.xyxy_px - box).max() < 0.5
            on = kp[:, 2] > 0
            assert np.array_equal(inst.kpt_xyv[:, 2], kp[:, 2])
            assert np.abs(inst.kpt_xyv[on, :2] - kp[on, :2]).max() < 0.5


def test_crops_shift_labels_and_keep_people_whole(run, tmp_path):
    path, facts = run
    out = tmp_path / "ds"
    export_runs([path], out, ExportConfig(tile_px=192, negatives=0.4, val_fraction=0, seed=3))
    rec = _record(out)
    pos = [i for i in rec["images"] if i["annotation_ids"]]
    assert pos and len(rec["images"]) > len(pos)  # negatives were found
    for img in pos:
        x0, y0, w, h = img["crop_xywh_px"]
        assert (w, h) == (192, 192)
        labels = read_yolo_labels(out / img["file"].replace("images", "labels").replace(".jpg", ".txt"), 192, 192)
        cids = [1 + (a - 1) % 2 for a in img["annotation_ids"]]  # build_run numbers near, far per frame
        for inst, cid in zip(labels, cids):
            box, kp = _gt_of(facts, img["frame"], cid)
            shifted = np.clip(box - [x0, y0, x0, y0], 0, 192)
            assert np.abs(inst.xyxy_px - shifted).max() < 0.5
            inside = (kp[:, 2] > 0) & (kp[:, 0] >= x0) & (kp[:, 0] < x0 + w) & (kp[:, 1] >= y0) & (kp[:, 1] < y0 + h)
            assert np.array_equal(inst.kpt_xyv[:, 2] > 0, inside)
            assert np.abs(inst.kpt_xyv[inside, :2] - (kp[inside, :2] - [x0, y0])).max() < 0.5
    for img in rec["images"]:
        if not img["annotation_ids"]:
            assert (out / img["file"].replace("images", "labels").replace(".jpg", ".txt")).read_text() == ""


def test_scale_and_height_range_select_the_far_person(run, tmp_path):
    path, facts = run
    far_h = facts["pixel_height"][2]
    near_h = facts["pixel_height"][1]
    assert far_h * 2 < near_h
    out = tmp_path / "ds"
    cfg = ExportConfig(tile_px=64, scale=2.0, height_px=(0, far_h * 2 + 4), negatives=0, val_fraction=0)
    export_runs([path], out, cfg)
    rec = _record(out)
    assert rec["images"] and all(i["annotation_ids"] for i in rec["images"])
    for img in rec["images"]:
        labels = read_yolo_labels(out / img["file"].replace("images", "labels").replace(".jpg", ".txt"), 128, 128)
        heights = [i.xyxy_px[3] - i.xyxy_px[1] for i in labels]
        assert min(abs(h - far_h * 2) for h in heights) < 1.0  # the far person, at twice its size


def test_flip_idx_maps_left_to_right():
    names = list(COCO_KEYPOINTS)
    for i, j in enumerate(FLIP_IDX):
        swapped = names[i].replace("left", "#").replace("right", "left").replace("#", "right")
        assert names[j] == swapped
    k = np.zeros((17, 3))
    k[5] = [10, 20, 2]  # left shoulder
    k[6] = [30, 20, 2]  # right shoulder
    f = flip_instance(Instance(np.array([5.0, 0, 40, 50]), k), 100)
    assert f.kpt_xyv[5].tolist() == [70, 20, 2]  # the new left shoulder is the old right one, mirrored
    assert f.kpt_xyv[6].tolist() == [90, 20, 2]
    assert f.xyxy_px.tolist() == [60, 0, 95, 50]


def test_data_yaml_declares_the_pose_layout(run, tmp_path):
    path, _ = run
    out = tmp_path / "ds"
    export_runs([path], out, ExportConfig(tile_px=0, negatives=0, val_fraction=0))
    doc = read_data_yaml(out / "data.yaml")
    assert doc["kpt_shape"] == [17, 3] and doc["flip_idx"] == list(FLIP_IDX) and doc["names"] == {0: "person"}
    assert Path(doc["path"]) == out.resolve() and doc["val"] == "images/train"
    bad = tmp_path / "bad.yaml"
    bad.write_text((out / "data.yaml").read_text().replace("[0, 2, 1,", "[0, 1, 2,"))
    with pytest.raises(RangebenchError, match="flip_idx"):
        read_data_yaml(bad)


def test_coco_export_is_valid_coco(run, tmp_path):
    from pycocotools.coco import COCO

    path, facts = run
    out = tmp_path / "ds"
    r = export_runs([path], out, ExportConfig(format="coco", tile_px=0, negatives=0, val_fraction=0))
    assert not (out / "labels").exists() and not (out / "data.yaml").exists()
    coco = COCO(r["coco"][0])
    assert len(coco.getImgIds()) == 3 and len(coco.getAnnIds()) == 6
    ann = coco.loadAnns(coco.getAnnIds(imgIds=[1]))[0]
    box, kp = _gt_of(facts, 0, 1)
    x, y, w, h = ann["bbox"]
    assert np.abs(np.array([x, y, x + w, y + h]) - box).max() < 0.5
    assert len(ann["keypoints"]) == 51 and coco.loadCats(1)[0]["keypoints"][5] == "left_shoulder"
    assert all((out / coco.loadImgs(i)[0]["file_name"]).is_file() for i in coco.getImgIds())


def test_same_seed_same_crops_other_seed_other_crops(run):
    path, _ = run
    from rangebench.runfolder import load_run

    runs = [load_run(path)]
    a = D.plan_crops(runs, ExportConfig(tile_px=160, val_fraction=0, seed=1))
    assert a == D.plan_crops(runs, ExportConfig(tile_px=160, val_fraction=0, seed=1))
    assert a != D.plan_crops(runs, ExportConfig(tile_px=160, val_fraction=0, seed=2))


def test_split_by_run_keeps_runs_whole(run, tmp_path):
    path, _ = run
    out = tmp_path / "ds"
    export_runs([path, path], out, ExportConfig(tile_px=0, negatives=0, split_by="run", val_fraction=0.5))
    rec = _record(out)
    split_of_run = {}
    for img in rec["images"]:
        split_of_run.setdefault(img["run"], set()).add(img["file"].split("/")[1])
    assert sorted(len(s) for s in split_of_run.values()) == [1, 1]
    assert {next(iter(s)) for s in split_of_run.values()} == {"train", "val"}
    assert "val: images/val" in (out / "data.yaml").read_text()
    with pytest.raises(RangebenchError, match="cannot be split"):
        export_runs([path], tmp_path / "one", ExportConfig(tile_px=0, val_fraction=0.2))


def test_failure_leaves_nothing(run, tmp_path, monkeypatch):
    path, _ = run
    out = tmp_path / "ds"
    calls = []

    def fail_on_second(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(*a, **k)

    real = D._write_image
    monkeypatch.setattr(D, "_write_image", fail_on_second)
    with pytest.raises(OSError):
        export_runs([path], out, ExportConfig(tile_px=0, negatives=0, val_fraction=0))
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_cli_errors_are_one_line(run, tmp_path):
    path, _ = run
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    for args, needle in [((path, "--out", tmp_path / "full"), "not empty"),
                         ((path, "--out", tmp_path / "a", "--height-px", "7"), "--height-px"),
                         ((path, "--out", tmp_path / "a", "--format", "voc"), "--format"),
                         ((tmp_path / "nope", "--out", tmp_path / "a"), "run folder not found")]:
        r = run_cli("export", *args)
        assert r.returncode == 1 and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = run_cli("export", path, "--out", tmp_path / "ok", "--tile", "0", "--val-fraction", "0", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["counts"]["train"]["instances"] == 6
