"""Real yolo11n-pose inference: backend vs ultralytics, keypoint shift across tiles,
the full-frame pass, video sweep and clear errors. Small frames, 320 px model input."""

from pathlib import Path

import numpy as np
import pytest

from rangebench.detect import (
    DetectorConfig,
    TileConfig,
    from_coco_results,
    load_detector,
    sweep_frame,
    sweep_video,
    tile_grid,
    to_coco_results,
)
from rangebench.errors import RangebenchError

BUS = Path(__import__("ultralytics").__file__).parent / "assets" / "bus.jpg"  # a real photo shipped with ultralytics


def _rgb(path):
    import cv2

    return np.ascontiguousarray(cv2.imread(str(path))[:, :, ::-1])


@pytest.fixture(scope="module")
def person():
    """One real person (ultralytics' bus.jpg), 122 x 475 px, standing."""
    return _rgb(BUS)[395:870, 228:350]


@pytest.fixture(scope="module")
def det320():
    return load_detector(DetectorConfig(imgsz=320, backend="torch"))


def _canvas(w, h, seed):
    rng = np.random.default_rng(seed)
    return (110 + rng.integers(-12, 13, (h, w, 3))).astype(np.uint8)


def _paste(canvas, person, x, y, height_px):
    import cv2

    s = height_px / person.shape[0]
    p = cv2.resize(person, (round(person.shape[1] * s), round(height_px)), interpolation=cv2.INTER_AREA)
    canvas[y:y + p.shape[0], x:x + p.shape[1]] = p
    return np.array([x, y, x + p.shape[1], y + p.shape[0]], float)


def _iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


def test_predict_matches_ultralytics_predictor():
    from ultralytics import YOLO

    det = load_detector(DetectorConfig(backend="torch"))
    img = _rgb(BUS)
    ours = det.predict([img])[0]
    ref = YOLO(str(det.weights_path), task="pose").predict(img[:, :, ::-1], imgsz=640, conf=0.25, iou=0.6,
                                                           verbose=False)[0]
    assert len(ours) == len(ref.boxes) == 4
    order = np.argsort(-ours.score)
    np.testing.assert_allclose(ours.xyxy_px[order], ref.boxes.xyxy.numpy(), atol=0.5)
    np.testing.assert_allclose(ours.kpt_xy_px[order], ref.keypoints.xy.numpy(), atol=0.5)
    np.testing.assert_allclose(ours.kpt_conf[order], ref.keypoints.conf.numpy(), atol=1e-3)


def test_person_across_a_tile_border_keeps_the_keypoints_of_the_whole_view(det320, person):
    # 960x540 frame, 320 px tiles with 64 px overlap: columns start at 0, 256, 512, 640.
    frame = _canvas(960, 540, seed=1)
    box = _paste(frame, person, 290, 100, 170)   # x 290..334: cut by tile 0 (..320), whole in tile 1 (256..576)
    cfg = TileConfig(tile_px=320, overlap_px=64, full_frame=False)
    assert tile_grid(960, 540, 320, 64)[:2] == [(0, 0, 320, 320), (256, 0, 576, 320)]
    dets = sweep_frame(det320, frame, cfg)
    assert len(dets) == 1, dets.source
    assert set(dets.source[0].split("+")) >= {"tile:0", "tile:1"}
    assert _iou(dets.xyxy_px[0], box) > 0.7
    # The merged detection is tile 1's, shifted by the tile origin (256, 0): same as the
    # model on that uncut crop.
    ref = det320.predict([frame[0:320, 256:576]])[0]
    assert len(ref) == 1
    np.testing.assert_allclose(dets.kpt_xy_px[0], ref.kpt_xy_px[0] + [256, 0], atol=1e-3)
    np.testing.assert_allclose(dets.xyxy_px[0], ref.xyxy_px[0] + [256, 0, 256, 0], atol=1e-3)
    np.testing.assert_allclose(dets.kpt_conf[0], ref.kpt_conf[0], atol=1e-6)
    # confident keypoints sit on the pasted person, in frame coordinates
    good = dets.kpt_conf[0] > 0.5
    assert good.sum() >= 10
    k = dets.kpt_xy_px[0][good]
    assert (k[:, 0] > box[0] - 5).all() and (k[:, 0] < box[2] + 5).all()
    assert (k[:, 1] > box[1] - 5).all() and (k[:, 1] < box[3] + 5).all()
    # head keypoints above the ankles (the frame was not flipped in the shift)
    assert dets.kpt_xy_px[0, 0, 1] < dets.kpt_xy_px[0, 15, 1] - 100


def test_full_frame_pass_finds_a_person_larger_than_a_tile(det320, person):
    frame = _canvas(960, 540, seed=2)
    box = _paste(frame, person, 400, 60, 440)    # 440 px tall: no 320 px tile holds it
    dets = sweep_frame(det320, frame, TileConfig(tile_px=320, overlap_px=64, full_frame=True, full_frame_imgsz=640))
    best = int(np.argmax([_iou(b, box) for b in dets.xyxy_px]))
    assert _iou(dets.xyxy_px[best], box) > 0.8
    assert dets.source[best].endswith("full") and "tile:" in dets.source[best]
    assert len(dets) == 1
    # COCO results round trip (the run folder's detections.json rows)
    rows = to_coco_results(7, dets)
    assert rows[0]["image_id"] == 7 and len(rows[0]["keypoints"]) == 51 and rows[0]["provenance"] == dets.source[0]
    back = from_coco_results(rows)[7]
    np.testing.assert_allclose(back.xyxy_px, dets.xyxy_px, atol=0.01)
    np.testing.assert_allclose(back.kpt_xy_px, dets.kpt_xy_px, atol=0.001)


def test_sweep_video_yields_frames_in_order_with_stride(det320, person, tmp_path):
    from rangebench.video import VideoWriter

    path = tmp_path / "clip.mp4"
    boxes = []
    with VideoWriter(path, 30, 640, 320) as w:
        for i in range(5):
            f = _canvas(640, 320, seed=10 + i)
            boxes.append(_paste(f, person, 200 + 20 * i, 40, 200))
            w.write(f)
    cfg = TileConfig(tile_px=320, overlap_px=64, full_frame=False)
    out = list(sweep_video(det320, path, cfg, stride=2, progress=False))
    assert [i for i, _ in out] == [0, 2, 4]
    for i, dets in out:
        assert len(dets) == 1 and _iou(dets.xyxy_px[0], boxes[i]) > 0.7
    assert [i for i, _ in sweep_video(det320, path, cfg, frames=[3, 1], progress=False)] == [1, 3]
    with pytest.raises(RangebenchError, match="has 5 frames, frame 9"):
        list(sweep_video(det320, path, cfg, frames=[9], progress=False))
    with pytest.raises(RangebenchError, match="video file not found"):
        list(sweep_video(det320, tmp_path / "nope.mp4", cfg, progress=False))
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video at all" * 100)
    with pytest.raises(RangebenchError, match="bad.mp4"):
        list(sweep_video(det320, bad, cfg, progress=False))


def test_missing_or_wrong_model_is_one_clear_error(tmp_path):
    with pytest.raises(RangebenchError, match=r"yolo11x-pose\.pt: model weights not found"):
        load_detector(DetectorConfig(model=str(tmp_path / "yolo11x-pose.pt")))
    junk = tmp_path / "weights.bin"
    junk.write_bytes(b"x")
    with pytest.raises(RangebenchError, match="unsupported model file"):
        load_detector(DetectorConfig(model=str(junk)))
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"not a torch file")
    with pytest.raises(RangebenchError, match="broken.pt: not a loadable pose model checkpoint"):
        load_detector(DetectorConfig(model=str(broken)))
    with pytest.raises(RangebenchError, match="backend: expected one of"):
        DetectorConfig(backend="tensorrt")


def test_openvino_export_is_cached_and_agrees_with_torch(det320, person, caplog):
    import logging

    frame = _canvas(960, 540, seed=3)
    boxes = [_paste(frame, person, 290, 100, 170), _paste(frame, person, 700, 200, 250)]
    cfg = TileConfig(tile_px=320, overlap_px=64, full_frame=True, full_frame_imgsz=640)
    ref = sweep_frame(det320, frame, cfg)
    ov_cfg = DetectorConfig(imgsz=320, backend="openvino")
    ov = load_detector(ov_cfg)
    assert ov.format == "openvino" and ov.model_path.name == "yolo11n-pose_openvino_model"
    assert ov.model_path.parent.name.endswith("-320")  # cache keyed by weights hash + imgsz
    with caplog.at_level(logging.INFO, logger="rangebench.detect.backend"):
        again = load_detector(ov_cfg)
    assert again.model_path == ov.model_path
    assert not any("exporting" in r.getMessage() for r in caplog.records)
    got = sweep_frame(ov, frame, cfg)
    assert len(got) == len(ref) == 2
    for b in boxes:
        i = int(np.argmax([_iou(x, b) for x in ref.xyxy_px]))
        j = int(np.argmax([_iou(x, b) for x in got.xyxy_px]))
        assert _iou(ref.xyxy_px[i], got.xyxy_px[j]) > 0.95
        assert abs(ref.score[i] - got.score[j]) < 0.03
        sure = (ref.kpt_conf[i] > 0.5) & (got.kpt_conf[j] > 0.5)
        assert np.abs(ref.kpt_xy_px[i][sure] - got.kpt_xy_px[j][sure]).max() < 4.0


def test_prepare_frame_batches_tiles_and_the_full_pass():
    from rangebench.detect import prepare_frame

    det = load_detector(DetectorConfig(backend="torch", batch=8))
    frame = np.zeros((2160, 3840, 3), np.uint8)
    frame[100, 700] = 255  # inside tile 1 (512..1152) at (188, 100); also in the full pass
    prep = prepare_frame(det, frame, TileConfig())
    shapes = [b.pixels.shape for b in prep.batches]
    assert shapes == [(8, 640, 640, 3)] * 4 + [(1, 736, 1280, 3)]   # 32 tiles + 1280x720 padded to 736
    assert sum(len(s) for s in prep.sources) == 33 and prep.sources[-1] == ["full"]
    assert prep.batches[0].pixels[1, 100, 188].tolist() == [255, 255, 255]
    np.testing.assert_allclose(prep.batches[-1].scales[0], [1 / 3, 1 / 3])
    assert prep.batches[-1].pixels[0, 730, 0].tolist() == [114, 114, 114]  # padding grey
    # a frame no larger than one tile: no full pass, one tile
    small = prepare_frame(det, np.zeros((360, 640, 3), np.uint8), TileConfig())
    assert [b.pixels.shape for b in small.batches] == [(1, 384, 640, 3)] and small.sources == [["tile:0"]]
    # 2x upsampling: 320 px tiles at imgsz 640
    up = prepare_frame(det, frame, TileConfig(tile_px=320, overlap_px=64, full_frame=False))
    assert sum(len(s) for s in up.sources) == 15 * 9
    assert up.batches[0].pixels.shape[1:] == (640, 640, 3)
    np.testing.assert_allclose(up.batches[0].scales[0], [2.0, 2.0])
