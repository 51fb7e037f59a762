"""Fine-tuning on an exported dataset (``rangebench.detect.train``): offline, a loadable
model, a training record; bad input is one line."""

from __future__ import annotations

import json
import socket

import pytest

from rangebench.detect.train import TrainConfig, train_pose_model
from rangebench.errors import RangebenchError
from rangebench.export import ExportConfig, export_runs
from rangebench.runio import file_sha256
from tests.helpers.evalscene import build_run


def test_bad_options_and_empty_data_are_one_line(tmp_path):
    with pytest.raises(RangebenchError, match="imgsz"):
        TrainConfig(imgsz=100)
    with pytest.raises(RangebenchError, match="device"):
        TrainConfig(device="tpu")
    with pytest.raises(RangebenchError, match="head_levels"):
        TrainConfig(head_levels=(0, 3))
    with pytest.raises(RangebenchError, match="freeze"):
        TrainConfig(head_levels=(0,), freeze=10)
    with pytest.raises(RangebenchError, match="dataset file not found"):
        train_pose_model(tmp_path / "nope.yaml", tmp_path / "out")


@pytest.mark.slow
def test_one_tiny_epoch_runs_offline_and_writes_a_loadable_model(tmp_path, monkeypatch):
    from rangebench.detect import DetectorConfig, load_detector

    build_run(tmp_path / "run", n_frames=3)
    export_runs([tmp_path / "run"], tmp_path / "ds", ExportConfig(tile_px=0, negatives=0, val_fraction=0))
    reached = []

    def no_network(*a, **k):
        reached.append(a[:1])
        raise OSError("network is off in this test")

    monkeypatch.setattr(socket, "getaddrinfo", no_network)
    monkeypatch.setattr(socket.socket, "connect", no_network)
    out = tmp_path / "model"
    rec = train_pose_model(tmp_path / "ds" / "data.yaml", out, TrainConfig(epochs=1, imgsz=160, batch=3, workers=0))
    assert reached == []  # nothing was looked up or connected to
    assert rec["status"] == "complete" and rec["data"]["train_images"] == 3
    assert rec["model_sha256"] == file_sha256(out / "far-pose.pt") and rec["model_mb"] < 10
    assert rec["data"]["exports"][0]["export_json_sha256"] == file_sha256(tmp_path / "ds" / "export.json")
    assert json.loads((out / "training_record.json").read_text())["options"]["seed"] == 0
    det = load_detector(DetectorConfig(model=str(out / "far-pose.pt"), backend="torch"))  # the no-code check passes
    assert det.kpt_shape == (17, 3)
    assert train_pose_model(tmp_path / "ds" / "data.yaml", out, TrainConfig(epochs=1, imgsz=160, batch=3,
                                                                             workers=0)) == rec  # done: not rerun


@pytest.mark.slow
def test_training_one_head_level_leaves_every_other_weight_as_it_was(tmp_path):
    """``head_levels=(0,)``: only the stride-8 box, class and keypoint branches change;
    the backbone, neck (weights and batch-norm statistics) and the other two levels are
    the start model's, value for value."""
    import torch

    from rangebench.detect.backend import default_weights

    build_run(tmp_path / "run", n_frames=3)
    export_runs([tmp_path / "run"], tmp_path / "ds", ExportConfig(tile_px=0, negatives=0, val_fraction=0))
    out = tmp_path / "model"
    rec = train_pose_model(tmp_path / "ds" / "data.yaml", out, TrainConfig(epochs=1, imgsz=160, batch=3, workers=0,
                                                                            lr0=0.01, head_levels=(0,)))
    assert rec["options"]["head_levels"] == [0]
    base = torch.load(str(default_weights()), map_location="cpu", weights_only=False)
    before = (base.get("ema") or base["model"]).half().state_dict()
    after = torch.load(str(out / "far-pose.pt"), map_location="cpu", weights_only=False)["model"].state_dict()
    trained = [k for k in before if k.startswith(("model.23.cv2.0.", "model.23.cv3.0.", "model.23.cv4.0."))]
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert trained and changed and changed <= set(trained)
    assert any("running_mean" in k for k in before if k not in trained)  # the statistics were compared too


def test_the_shipped_far_model_is_recorded_safe_and_small():
    """``--model far``: the shipped file is the one its training record names (sha256),
    loads without running code, is <= 10 MB, carries its licence, and has a detector curve."""
    from rangebench.detect.backend import operating_conf, resolve_model
    from rangebench.detect.curve import find_curve
    from rangebench.detect.weights import check_no_code

    path = resolve_model("far")
    rec = json.loads(path.with_name("far-pose.training_record.json").read_text())
    assert rec["model_sha256"] == file_sha256(path) and path.stat().st_size <= 10e6
    assert rec["status"] == "complete" and "AGPL-3.0" in rec["license"]
    assert "AGPL-3.0" in (path.parent / "README.md").read_text()
    check_no_code(path)
    doc, _ = find_curve(rec["model_sha256"])
    assert doc["model_sha256"] == rec["model_sha256"] and doc["fit"]["h50_px"] < 60
    assert doc["conf"] == rec["operating_conf"] == operating_conf("far")  # the curve at the model's own threshold
    assert doc["kinds"]["real cutout"]["fit"]["h50_px"] < 60


def test_a_broken_operating_threshold_is_one_line_naming_the_record(tmp_path, monkeypatch):
    from rangebench.detect import backend

    (tmp_path / "far-pose.pt").write_bytes(b"x")
    monkeypatch.setattr(backend, "shipped_model", lambda name: tmp_path / "far-pose.pt")
    for text in ('{"operating_conf": 1.5}', "{not json"):
        (tmp_path / "far-pose.training_record.json").write_text(text)
        with pytest.raises(RangebenchError, match="far-pose.training_record.json"):
            backend.operating_conf("far")
    (tmp_path / "far-pose.training_record.json").write_text("{}")
    assert backend.operating_conf("far") == backend.DEFAULT_CONF
