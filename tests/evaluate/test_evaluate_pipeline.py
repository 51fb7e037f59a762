"""run_eval in-process on a real run folder whose detections come from a literal set
stored as a previous sweep would have (no model): resort protocol, geometry distances,
the detections cache rules."""

import json
from pathlib import Path

import numpy as np
import pytest

from rangebench import protocols
from rangebench.detect import DetectorConfig, TileConfig
from rangebench.evaluate.pipeline import EvalOptions, detector_key, run_eval
from rangebench.runfolder import load_run
from rangebench.types import PoseDetections
from tests.helpers.detections import TILES, det_from_gt, store_run_detections
from tests.helpers.evalscene import build_run


@pytest.fixture(scope="module")
def resort_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("resort") / "r"
    facts = build_run(run, n_frames=8, far_xy=None, protocol="resort", sequence_length=4)
    return run, facts


def test_resort_central_track_and_geometry_distance(resort_run):
    run, facts = resort_run
    distractor = PoseDetections(np.array([[600, 340, 630, 380]], float), np.array([0.9]), np.zeros((1, 17, 2)),
                                np.zeros((1, 17)))
    dets = {}
    for f in range(8):
        if f in (4, 5):  # the subject is missed in two frames of the second sequence
            dets[f] = PoseDetections.empty()
            continue
        dets[f] = PoseDetections.concat([det_from_gt(facts["box"][(f, 1)], facts["kpts"][(f, 1)]), distractor])
    store_run_detections(run, dets)
    res = run_eval(EvalOptions(run=run, bins="0,5,10,20", tiles=TILES, rerun=False, progress=False, n_boot=200), protocols.get)
    assert res["detections_cached"] and res["protocol"] == "resort" and res["tracker"] == "central-greedy"
    metrics = json.loads((run / "metrics.json").read_text())
    rows = sorted(metrics["rows"], key=lambda r: r["sequence"])
    assert [r["detection_rate"] for r in rows] == [1.0, 0.5]  # frame 0 starts on the central person, not the corner box
    assert rows[0]["visible_keypoints"] == 17
    gt_d = facts["distance_m"][1]
    for r in rows:
        assert r["gt_distance_m"] == pytest.approx(gt_d, rel=1e-3)  # the camera moves 2 cm a frame
        # the ankle pixel is cast onto the ground: a few cm above the foot point -> within 3 %
        assert r["distance_m"] == pytest.approx(gt_d, rel=0.03)
        # the clip's subject; its series is what was placed (an avatar), not "real": no camera took its pixels
        assert r["source"] == "avatar" and r["character_id"] == 1 and r["intent"] == "go away"
    e = next(b for b in res["bins"] if b["bin"] == "5-10")
    assert e["series"] == "avatar" and e["n_characters"] == 2 and e["detection_rate"] == 0.75
    tracks = json.loads((run / "tracks.json").read_text())
    assert tracks["central_track"]["4"] is None and tracks["central_track"]["0"] == 0
    assert 0.97 * gt_d < tracks["distance_m"]["0"] < 1.03 * gt_d


def test_foot_pixel_falls_back_to_box_bottom():
    d = PoseDetections(np.array([[10, 20, 30, 100]], float), np.ones(1), np.full((1, 17, 2), 50.0),
                       np.zeros((1, 17)))
    assert list(d.foot_px()[0]) == [20.0, 100.0]
    conf = np.zeros((1, 17)); conf[0, 15] = 0.9
    kxy = np.zeros((1, 17, 2)); kxy[0, 15] = [22, 97]; kxy[0, 16] = [99, 99]
    d2 = PoseDetections(d.xyxy_px, d.score, kxy, conf)
    assert list(d2.foot_px()[0]) == [22.0, 97.0]  # only the confident ankle


def test_cache_is_rejected_when_key_or_file_changes(resort_run, tmp_path):
    import shutil

    run = tmp_path / "r2"
    shutil.copytree(resort_run[0], run)
    facts = resort_run[1]
    store_run_detections(run, {f: det_from_gt(facts["box"][(f, 1)], facts["kpts"][(f, 1)]) for f in range(8)})
    from rangebench.detect.run_sweep import cached_detections as _cached_detections

    r = load_run(run)
    frames = list(range(8))
    key = detector_key(DetectorConfig(), TILES, 1, r)
    assert _cached_detections(r, key, frames) is not None
    assert _cached_detections(r, detector_key(DetectorConfig(conf=0.3), TILES, 1, r), frames) is None
    assert _cached_detections(r, detector_key(DetectorConfig(), TileConfig(tile_px=320, full_frame=False), 1, r),
                              frames) is None
    assert _cached_detections(r, detector_key(DetectorConfig(), TILES, 2, r), frames) is None
    # detections.json edited after the key was written: not trusted
    (run / "detections.json").write_text("[]")
    assert _cached_detections(r, key, frames) is None


def test_intent_columns_filled_by_a_real_classifier(tmp_path):
    """An (untrained, seeded) intent checkpoint classifies the tracked subject's 64-frame
    sequence; the bin's accuracy and c10 columns are computed from those predictions."""
    import torch

    from rangebench.intent.classifier import save_checkpoint
    from rangebench.intent.models import build_model
    from rangebench.types import INTENTS

    run = tmp_path / "r64"
    facts = build_run(run, n_frames=64, far_xy=None, protocol="resort", sequence_length=64, move_m=0.0)
    rng = np.random.default_rng(0)
    dets = {}
    for f in range(64):
        kpv = np.array(facts["kpts"][(f, 1)], float)
        kpv[:, :2] += rng.normal(0, 1.0, (17, 2))  # a detector's jitter, so windows differ
        dets[f] = det_from_gt(facts["box"][(f, 1)], kpv)
    store_run_detections(run, dets)
    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "mlp.pt", build_model("mlp"), classes=INTENTS, hparams={})
    res = run_eval(EvalOptions(run=run, bins="0,10", tiles=TILES, rerun=False, progress=False, n_boot=100,
                               intent_model=str(ckpt)), protocols.get)
    assert res["intent"] == "ok"
    row = json.loads((run / "metrics.json").read_text())["rows"][0]
    assert row["intent"] == "go away" and row["intent_pred"] in INTENTS
    assert row["n_intent_windows"] >= 1 and 0.0 <= row["c10"] <= 1.0
    e = res["bins"][0]
    assert e["n_intent"] == 1
    assert e["intent_accuracy"] == (1.0 if row["intent_pred"] == "go away" else 0.0)
    assert e["c10_mean"] == pytest.approx(row["c10"])
    assert e["coverage_c10_0.8"] == (1.0 if row["c10"] >= 0.8 else 0.0)
    # metrics.json names the classifier: this one has ten classes, no 'none', no training record
    ic = json.loads((run / "metrics.json").read_text())["intent_classifier"]
    assert ic["name"] == "mlp" and ic["path"] == str(ckpt) and ic["includes_none"] is False
    assert ic["caption"] == "mlp (rangebench checkpoint): 10 classes, no 'none' class; trained on not recorded"


def test_park_stride_evaluates_every_kth_frame_and_says_so(tmp_path):
    run = tmp_path / "park"
    facts = build_run(run, n_frames=6, move_m=0.0)
    # literal detections of the near person on the evaluated frames 0, 2, 4 (stride 2)
    dets = {f: det_from_gt(facts["box"][(f, 1)], facts["kpts"][(f, 1)]) for f in (0, 2, 4)}
    store_run_detections(run, dets, stride=2)
    res = run_eval(EvalOptions(run=run, bins="0,10,20,30", tiles=TILES, stride=2, rerun=False, progress=False,
                               n_boot=100), protocols.get)
    assert res["detections_cached"] and res["stride"] == 2 and res["n_frames_evaluated"] == 3
    assert res["stride_note"] == "every 2nd frame evaluated"
    near = next(e for e in res["bins"] if e["bin"] == "0-10" and e["series"] == "avatar")
    assert near["n_frames"] == 3 and near["detection_rate"] == 1.0 and near["visible_keypoints"] == 17
    assert near["oks_ap"] > 0.9  # detections at the GT keypoints
    man = json.loads((run / "eval_manifest.json").read_text())
    assert man["options"]["stride"] == 2 and json.loads((run / "metrics.json").read_text())["stride"] == 2


@pytest.mark.parametrize("edit, message", [
    (lambda run: (run / "poses.npz").write_bytes(b"junk"), "poses.npz"),
    (lambda run: (run / "composite.mp4").write_bytes(b"junk"), "composite.mp4"),
    (lambda run: (run / "camera.json").write_text('{"fx": 1}'), "camera.json"),
    (lambda run: (run / "manifest.json").unlink(), "manifest.json"),
    (lambda run: (run / "ground_truth.json").write_text('{"images": [], "annotations": [{"id": 1}]}'),
     "ground_truth.json: annotations[0] has no 'image_id'"),
])
def test_broken_run_folders_name_the_file(tmp_path, edit, message):
    from rangebench.errors import RangebenchError

    run = tmp_path / "b"
    build_run(run, n_frames=2, far_xy=None, move_m=0.0)
    edit(run)
    with pytest.raises(RangebenchError, match=message.replace(".", r"\.").replace("[", r"\[")):
        run_eval(EvalOptions(run=run, tiles=TILES, rerun=False, progress=False), protocols.get)


def test_stride_note():
    from rangebench.evaluate.report import stride_note

    assert [stride_note(k) for k in (1, 2, 3, 4, 11, 12, 21, 22)] == [
        "every frame evaluated"] + [f"every {k} frame evaluated" for k in ("2nd", "3rd", "4th", "11th", "12th", "21st", "22nd")]


def test_bad_options():
    from rangebench.errors import RangebenchError

    with pytest.raises(RangebenchError, match="stride: expected"):
        EvalOptions(run=Path("x"), stride=0)
    with pytest.raises(RangebenchError, match="run folder not found"):
        run_eval(EvalOptions(run=Path("/nonexistent/run"), rerun=False, progress=False), protocols.get)
    with pytest.raises(RangebenchError, match="bins: "):
        run_eval(EvalOptions(run=Path("/nonexistent/run"), bins="ten", rerun=False, progress=False), protocols.get)


def test_eval_options_fields_are_typed():
    """The detector, tile, tiling and worker options name their config types (resolvable
    at run time: no import cycle), and the defaults come from those types."""
    import typing

    from rangebench.detect.adaptive import AdaptiveConfig
    from rangebench.schedule import Workers

    hints = typing.get_type_hints(EvalOptions)
    assert hints["detector"] == DetectorConfig | None and hints["tiles"] == TileConfig | None
    assert hints["tiling"] == AdaptiveConfig | None and hints["workers"] == Workers | None
    opts = EvalOptions(run=Path("x"), stride=3)
    assert opts.detector_config == DetectorConfig() and opts.tile_config == TileConfig()
    assert opts.frames(10) == [0, 3, 6, 9]


def test_intent_annotation_says_why_it_did_not_run():
    """``intent.annotate`` (eval's intent stage) leaves the rows alone and says why when
    it is off or the frames are strided."""
    from rangebench.intent.annotate import annotate

    rows = [{"sequence": 0, "character_id": 1, "intent": "go away"}]
    assert annotate(rows, {}, {}, enabled=False) == ("intent disabled (--no-intent)", None)
    assert annotate(rows, {}, {}, stride=2) == ("intent needs every frame (60-frame windows); skipped at --stride 2",
                                                None)
    assert rows == [{"sequence": 0, "character_id": 1, "intent": "go away"}]
