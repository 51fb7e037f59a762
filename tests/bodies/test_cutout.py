"""Cutouts: the shipped ones load, the loader rejects broken folders with one clear line,
and extraction from a rendered clip recovers the person's mask and keypoints."""

import json
import shutil

import cv2
import numpy as np
import pytest

from rangebench.bodies.cutout import extract_cutout, load_cutout, save_cutout
from rangebench.env import PROJECT_ROOT
from rangebench.errors import RangebenchError
from tests.helpers.cli import run_cli

SHIPPED = PROJECT_ROOT / "avatars" / "cutouts"


@pytest.mark.parametrize("name,intent", [("rendered_go_away", "go away"), ("rendered_happy_to_see_you", "happy to see you")])
def test_shipped_cutouts(name, intent):
    c = load_cutout(SHIPPED / name)
    assert c.n_frames == 120 and c.fps == 30.0 and c.intent == intent
    assert "not a real person" in c.meta["source"]
    h, w = c.frames_rgba[0].shape[:2]
    assert 150 <= h <= 260
    assert c.keypoints.shape == (120, 17, 3)
    # the keypoints lie on the person: most confident ones on opaque pixels
    on = []
    for t in range(0, 120, 10):
        a = cv2.dilate(c.frames_rgba[t][..., 3], np.ones((5, 5), np.uint8)) > 0
        for x, y, conf in c.keypoints[t]:
            if conf > 0.5:
                on.append(a[min(int(y), h - 1), min(int(x), w - 1)])
    assert np.mean(on) > 0.9


def _tiny(tmp_path, n=3, size=(20, 40)):
    rng = np.random.default_rng(0)
    frames = [np.dstack([rng.integers(0, 255, size + (3,), dtype=np.uint8), np.full(size, 255, np.uint8)]) for _ in range(n)]
    kp = np.tile(np.array([10.0, 20.0, 0.9]), (n, 17, 1))
    meta = {"intent": "surprise", "height_m": 1.7, "fps": 25.0, "source": "test pattern"}
    return save_cutout(tmp_path / "c", frames, kp, meta), frames, kp


def test_round_trip(tmp_path):
    folder, frames, kp = _tiny(tmp_path)
    c = load_cutout(folder)
    assert all(np.array_equal(a, b) for a, b in zip(c.frames_rgba, frames))
    assert np.allclose(c.keypoints, kp) and c.meta["format"] == "rangebench-cutout-1" and c.meta["size"] == [40, 20]


def _edit_json(path, **changes):
    d = json.loads(path.read_text())
    d.update(changes)
    path.write_text(json.dumps(d))


def test_loader_errors(tmp_path):
    with pytest.raises(RangebenchError, match="cutout folder not found"):
        load_cutout(tmp_path / "nope")
    folder, _, _ = _tiny(tmp_path)

    def broken(fn):
        d = tmp_path / f"b{len(list(tmp_path.iterdir()))}"
        shutil.copytree(folder, d)
        fn(d)
        return d

    cases = [
        (lambda d: (d / "meta.json").unlink(), r"meta.json: meta.json missing"),
        (lambda d: (d / "meta.json").write_text("{oops"), r"meta.json: not valid JSON"),
        (lambda d: _edit_json(d / "meta.json", intent="waving"), r"meta.json: intent: expected one of"),
        (lambda d: _edit_json(d / "meta.json", height_m=17.5), r"meta.json: height_m: expected a person's height"),
        (lambda d: _edit_json(d / "meta.json", fps=0), r"meta.json: fps: expected a number > 0"),
        (lambda d: _edit_json(d / "meta.json", source=""), r"meta.json: source"),
        (lambda d: (d / "keypoints.json").unlink(), r"keypoints.json: keypoints.json missing"),
        (lambda d: (d / "keypoints.json").write_text(json.dumps({"keypoints": [[[1, 2]] * 17] * 3})), r"keypoints must be \(frames, 17, 3\)"),
        (lambda d: (d / "frame_00002.png").unlink(), r"has 3 frames of keypoints but the folder has 2 frame PNGs"),
        (lambda d: (d / "frame_00001.png").write_bytes(b"\x89PNG broken"), r"frame_00001.png: not a readable PNG"),
        (lambda d: cv2.imwrite(str(d / "frame_00001.png"), np.zeros((20, 40, 3), np.uint8)), r"frame_00001.png: expected an 8-bit RGBA"),
        (lambda d: cv2.imwrite(str(d / "frame_00002.png"), np.zeros((21, 40, 4), np.uint8)), r"frame_00002.png: size 40x21 differs"),
    ]
    for fn, msg in cases:
        with pytest.raises(RangebenchError, match=msg):
            load_cutout(broken(fn))


@pytest.fixture(scope="module")
def rendered_clip(tmp_path_factory):
    """A 24-frame 256x256 clip of a mannequin waving over a static backdrop, with the
    true alpha of every frame and the clean plate."""
    from rangebench import camera
    from rangebench.bodies import generate_motion, get_body
    from rangebench.bodies.preview import background
    from rangebench.bodies.rendering import render_character
    from rangebench.render import Renderer
    from rangebench.video import VideoWriter

    d = tmp_path_factory.mktemp("clip")
    m = generate_motion("happy to see you", 4, n_frames=24)
    ps = get_body("mannequin").pose(m, height_m=1.75, palette_seed=3)
    cam = camera.intrinsics(256, 256, hfov_deg=45)
    pose = camera.camera_pose([0.0, -3.6, 1.4], pitch_rad=np.radians(-7))
    bg = background(256, 256, 5, horizon=0.45, path=False)
    cv2.imwrite(str(d / "plate.png"), bg[..., ::-1])
    alphas = []
    with Renderer() as r, VideoWriter(d / "clip.mp4", 30, 256, 256, crf=16) as w:
        for t in range(24):
            res = render_character(r, ps, t, [0, 0, 0], np.pi + 0.3, cam, pose)[0]
            x0, y0, vw, vh = res.viewport
            a = np.zeros((256, 256), np.float32)
            a[y0:y0 + vh, x0:x0 + vw] = res.rgba[..., 3] / 255.0
            f = bg.astype(np.float32)
            f[y0:y0 + vh, x0:x0 + vw] = res.rgba[..., :3] * a[y0:y0 + vh, x0:x0 + vw, None] + f[y0:y0 + vh, x0:x0 + vw] * (1 - a[y0:y0 + vh, x0:x0 + vw, None])
            w.write(np.clip(f + 0.5, 0, 255).astype(np.uint8))
            alphas.append(a > 0.5)
    return d, alphas


@pytest.mark.parametrize("method", ["bgsub", "grabcut"])
def test_extract_from_rendered_clip(rendered_clip, tmp_path, method):
    d, alphas = rendered_clip
    kw = {"background": d / "plate.png"} if method == "bgsub" else {"method": "grabcut"}
    r = extract_cutout(d / "clip.mp4", tmp_path / "cut", intent="happy to see you", height_m=1.8, **kw)
    assert r["mask_method"] == method and r["n_frames"] == 24 and r["detected_frames"] >= 22
    c = load_cutout(tmp_path / "cut")
    x0, y0, x1, y1 = c.meta["crop_xyxy_px"]
    ious = []
    for t in range(0, 24, 4):
        est = c.frames_rgba[t][..., 3] > 127
        true = alphas[t][y0:y1, x0:x1]
        assert alphas[t].sum() == true.sum()  # the crop holds the whole person
        ious.append((est & true).sum() / (est | true).sum())
    assert np.mean(ious) > (0.9 if method == "bgsub" else 0.7), ious
    # confident keypoints sit on the true silhouette (3 px slack)
    grown = [cv2.dilate(a[y0:y1, x0:x1].astype(np.uint8), np.ones((7, 7), np.uint8)) > 0 for a in alphas]
    hits = [grown[t][int(y), int(x)] for t in range(24) for x, y, conf in c.keypoints[t] if conf > 0.5]
    assert len(hits) > 24 * 10 and np.mean(hits) > 0.95


def test_extract_auto_static_person_falls_back_to_grabcut(rendered_clip, tmp_path):
    """A person standing in place is part of the median background: auto switches to GrabCut."""
    d, _ = rendered_clip
    r = extract_cutout(d / "clip.mp4", tmp_path / "cut", intent="happy to see you", max_frames=6)
    assert r["mask_method"] == "grabcut" and r["n_frames"] == 6


def test_cli_cutout_errors(tmp_path):
    r = run_cli("avatars", "cutout", tmp_path / "missing.mp4", "--intent", "go away", "--out", tmp_path / "o")
    assert r.returncode == 1 and "missing.mp4: video file not found" in r.stderr and "Traceback" not in r.stderr
    (tmp_path / "bad.mp4").write_bytes(b"not a video")
    r = run_cli("avatars", "cutout", tmp_path / "bad.mp4", "--intent", "go away", "--out", tmp_path / "o")
    assert r.returncode == 1 and "bad.mp4" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_seg_model_checks(rendered_clip, tmp_path):
    from rangebench.detect.backend import default_weights

    d, _ = rendered_clip
    with pytest.raises(RangebenchError, match="seg.pt: segmentation model weights not found"):
        extract_cutout(d / "clip.mp4", tmp_path / "c", intent="go away", seg_model=tmp_path / "seg.pt", max_frames=2)
    with pytest.raises(RangebenchError, match="is a pose model, not a segmentation model"):
        extract_cutout(d / "clip.mp4", tmp_path / "c", intent="go away", seg_model=default_weights(), max_frames=2)
    with pytest.raises(RangebenchError, match="mask: 'seg' needs seg_model"):
        extract_cutout(d / "clip.mp4", tmp_path / "c", intent="go away", method="seg")
    assert not (tmp_path / "c").exists()
