"""INT8 OpenVINO: the shipped yolo11n-pose quantised offline with NNCF on a few frames of
a rendered clip, cached by calibration set, and detecting like the f32 model."""


import numpy as np
import pytest

from rangebench.detect import DetectorConfig, TileConfig, load_detector, sweep_frame  # noqa: E402
from rangebench.errors import RangebenchError  # noqa: E402
from tests.helpers.evalscene import build_run

pytest.importorskip("nncf", reason="INT8 needs nncf (pinned in pyproject; pip install nncf==3.4.0)")

from rangebench.detect.int8 import calibration_frames, load_int8_detector  # noqa: E402


def test_calibration_frames_spread_over_all_videos():
    assert calibration_frames([120, 120], 8) == [(0, 0), (0, 34), (0, 68), (0, 102), (1, 17), (1, 51), (1, 85),
                                                 (1, 119)]
    assert calibration_frames([3], 8) == [(0, 0), (0, 1), (0, 2)]
    with pytest.raises(RangebenchError, match="no frames"):
        calibration_frames([0], 8)


def test_int8_needs_openvino_and_calibration():
    with pytest.raises(RangebenchError, match="precision: int8 needs the openvino backend"):
        DetectorConfig(backend="torch", precision="int8")
    with pytest.raises(RangebenchError, match="precision: expected one of auto, f32, int8"):
        DetectorConfig(precision="fp16")
    with pytest.raises(RangebenchError, match="precision: int8 needs calibration frames"):
        load_detector(DetectorConfig(precision="int8"))


def test_precision_environment_variable(monkeypatch):
    """RANGEBENCH_OV_PRECISION=f32 replaces "auto" only; a bad value is one line naming it."""
    monkeypatch.setenv("RANGEBENCH_OV_PRECISION", "f32")
    assert DetectorConfig().precision == "f32" and DetectorConfig(precision="int8").precision == "int8"
    monkeypatch.setenv("RANGEBENCH_OV_PRECISION", "auto")
    assert DetectorConfig().precision == "auto"
    monkeypatch.delenv("RANGEBENCH_OV_PRECISION")
    assert DetectorConfig().precision == "auto"
    monkeypatch.setenv("RANGEBENCH_OV_PRECISION", "bf16")
    with pytest.raises(RangebenchError, match="^RANGEBENCH_OV_PRECISION: expected f32 or auto, got 'bf16'$"):
        DetectorConfig()


def test_int8_quantises_offline_and_detects_like_f32(tmp_path, monkeypatch):
    # no network: a download attempt would fail loudly instead of hanging
    monkeypatch.setenv("YOLO_OFFLINE", "1")
    run = tmp_path / "run"
    facts = build_run(run, n_frames=4, move_m=0.05)
    video = run / "composite.mp4"
    tiles = TileConfig()  # a 640x384 frame is one tile: one calibration input per frame
    root = tmp_path / "models"
    cfg = DetectorConfig(precision="int8")
    q = load_int8_detector(cfg, [video], tiles, n_frames=4, n_samples=4, root=root)
    xml = list(root.glob("int8-*/*_openvino_model/*.xml"))
    assert len(xml) == 1 and q.model_path == xml[0].parent and q.name == "yolo11n-pose.pt"
    assert len(q.calibration_key) == 64
    # the graph really holds INT8 weights and fake-quantise nodes
    import openvino as ov

    ops = {op.get_type_name() for op in ov.Core().read_model(str(xml[0])).get_ops()}
    assert "FakeQuantize" in ops or "FakeConvert" in ops
    # cached: a second load with the same calibration set quantises nothing new
    mtime = xml[0].stat().st_mtime_ns
    again = load_int8_detector(cfg, [video], tiles, n_frames=4, n_samples=4, root=root)
    assert again.model_path == q.model_path and xml[0].stat().st_mtime_ns == mtime
    # another calibration set (other frames, other tiling) is another cache key
    from rangebench.detect.int8 import calibration_key

    picks = calibration_frames([4], 4)
    assert calibration_key([video], picks, tiles, 640, 4) == q.calibration_key
    assert calibration_key([video], picks[:2], tiles, 640, 4) != q.calibration_key
    assert calibration_key([video], picks, TileConfig(tile_px=320), 640, 4) != q.calibration_key

    from rangebench import video as vid

    frame = vid.read_frame(video, 0)
    f32 = sweep_frame(load_detector(DetectorConfig(precision="f32")), frame, tiles)
    i8 = sweep_frame(q, frame, tiles)
    gt = np.array(facts["box"][(0, 1)])  # the near rendered person, ~200 px tall
    def best(d):
        from rangebench.evaluate.matching import iou_matrix

        iou = iou_matrix(gt[None], d.xyxy_px)[0]
        return int(np.argmax(iou)), float(iou.max())

    jf, iou_f = best(f32)
    ji, iou_i = best(i8)
    assert iou_f > 0.6 and iou_i > 0.6
    assert abs(i8.score[ji] - f32.score[jf]) < 0.1
    # keypoints within a few pixels of f32's on a ~200 px person
    both = (f32.kpt_conf[jf] > 0.5) & (i8.kpt_conf[ji] > 0.5)
    assert both.sum() >= 10
    err = np.linalg.norm(i8.kpt_xy_px[ji][both] - f32.kpt_xy_px[jf][both], axis=1)
    assert np.median(err) < 4.0, err
