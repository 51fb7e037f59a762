"""Range-adaptive tiling: expected person height per row from the pose, layouts (horizon,
coverage, determinism, the range goal's budget), the pose-less fallback, the detector
curve's fit, and the sweep running a layout (uniform layout = today's sweep exactly)."""

import math

import numpy as np
import pytest

from rangebench import camera as geo
from rangebench.detect.adaptive import AdaptiveConfig, AdaptiveTiler, adaptive_layout, uniform_layout
from rangebench.detect.curve import ReliableBand, band_from_document, curve_document, fit_logistic
from rangebench.detect.tiling import TileConfig

CAM = geo.intrinsics(1920, 1080, hfov_deg=70.0)
BAND = ReliableBand(lo_px=100.0, cut_px=86.0, hi_px=400.0)


def _first_order_height(cam, pose, ground_pt, height_m=1.75):
    """f * H_perp / d at the person's mid-height: the pinhole's first-order image length
    of a vertical segment (u the vertical in camera axes, (X, Y, Z) its midpoint)."""
    mid = np.asarray(ground_pt, float) + [0, 0, height_m / 2]
    X, Y, Z = pose.world_to_cam(mid[None])[0]
    ux, uy, uz = pose.R_cam_from_world @ np.array([0.0, 0.0, 1.0])
    return height_m * math.hypot(cam.fx * (ux - X / Z * uz), cam.fy * (uy - Y / Z * uz)) / Z


@pytest.mark.parametrize("pitch_deg,alt_m", [(-90, 40.0), (-25, 20.0), (-60, 30.0)])
def test_person_height_per_row_matches_f_h_over_d(pitch_deg, alt_m):
    pose = geo.camera_pose([0, 0, alt_m], pitch_rad=math.radians(pitch_deg))
    rows = geo.person_height_per_row(CAM, pose, n_columns=1)  # the principal column
    checked = 0
    for v in range(0, CAM.height_px, 37):
        if not rows.ground_hit[v] or rows.height_px[v] < 3:
            continue
        hit = geo.pixel_to_ground(CAM, pose, [[CAM.cx, v + 0.5]])
        ref = _first_order_height(CAM, pose, hit.point_m[0])
        assert rows.height_px[v] == pytest.approx(ref, rel=0.03), v
        assert rows.range_m[v] == pytest.approx(hit.slant_range_m[0], rel=1e-9)
        checked += 1
    assert checked >= 20


def test_person_height_literal_horizontal_camera():
    """Camera at the person's mid-height looking level: the feet at row v are at depth
    d = 0.875 fy / (v - cy) and the person is exactly fy * 1.75 / d = 2 (v - cy) px tall;
    rows at and above the horizon (v <= cy) see no ground."""
    pose = geo.camera_pose([0, 0, 0.875], pitch_rad=0.0)
    rows = geo.person_height_per_row(CAM, pose, n_columns=1)
    v = np.arange(CAM.height_px) + 0.5
    below = v > CAM.cy + 1
    np.testing.assert_allclose(rows.height_px[below], 2 * (v[below] - CAM.cy), rtol=1e-9)
    assert not rows.ground_hit[v <= CAM.cy].any()


def test_horizon_rows_not_swept():
    pitch = math.radians(-10.0)
    pose = geo.camera_pose([0, 0, 20.0], pitch_rad=pitch)
    horizon_row = CAM.cy - CAM.fy * math.tan(-pitch)  # 540 - 960.0 * tan(10 deg) / tan(35 deg)...
    lay = adaptive_layout(CAM, pose, BAND, AdaptiveConfig(goal="range", budget_ratio=100), TileConfig(), 640)
    first = lay.skipped[0]
    assert first.reason == "above the horizon" and first.row0 == 0
    assert abs(first.row1 - horizon_row) <= 1.0
    assert all(b.row0 >= first.row1 for b in lay.bands)


def _layouts(goal, **kw):
    cam = geo.intrinsics(3840, 2160, dfov_deg=82.0)
    out = []
    for alt, pitch in ((8, -16), (14, -22), (20, -28)):
        pose = geo.camera_pose([0, 0, alt], pitch_rad=math.radians(pitch), yaw_rad=0.3)
        out.append((cam, pose, adaptive_layout(cam, pose, BAND, AdaptiveConfig(goal=goal, **kw), TileConfig(), 640)))
    return out


@pytest.mark.parametrize("goal", ["speed", "range"])
def test_layout_covers_every_sweepable_row_and_is_deterministic(goal):
    for cam, pose, lay in _layouts(goal):
        again = adaptive_layout(cam, pose, BAND, AdaptiveConfig(goal=goal), TileConfig(), 640)
        np.testing.assert_array_equal(lay.tiles, again.tiles)
        np.testing.assert_array_equal(lay.tile_scale, again.tile_scale)
        rows = geo.person_height_per_row(cam, pose)
        swept = np.zeros(cam.height_px, bool)
        for b in lay.bands:
            swept[b.row0:b.row1] = True
            t = lay.tiles[lay.tile_band == b.index]
            assert (t[:, 2] - t[:, 0] == b.tile_px).all() and b.tile_px == round(640 / b.scale)
            for r in range(b.row0, b.row1, 7):  # a standing person with feet at r fits in one tile row
                top = r - rows.height_max_px[r]
                inside = t[(t[:, 1] <= max(top, 0)) & (t[:, 3] >= r + 1)]
                assert len(inside), (b, r)
                assert inside[:, 0].min() == 0 and inside[:, 2].max() == cam.width_px
        for s in lay.skipped:
            assert not swept[s.row0:s.row1].any()
            swept[s.row0:s.row1] = True
        assert swept.all()  # every row is in a band or named as skipped
        assert np.isin(lay.tile_scale, AdaptiveConfig().scales).all()


def test_goals_spend_as_told():
    tc = TileConfig()
    size = (3840, 2160)
    uni = uniform_layout(*size, tc, 640).cost(640, size, tc.full_frame_imgsz)
    for (_, _, fast), (_, _, far) in zip(_layouts("speed"), _layouts("range")):
        assert fast.cost(640, size, 1280) < uni  # far rows dropped, near rows downsampled
        assert far.cost(640, size, 1280) <= AdaptiveConfig().budget_ratio * uni + 1e-9
        assert fast.tile_scale.max() <= 1.0 < far.tile_scale.max()
        reach = lambda lay: max(b.range_max_m for b in lay.bands)  # noqa: E731
        assert reach(far) > reach(fast)


def test_max_range_skips_far_rows():
    cam, pose, _ = _layouts("range")[0]
    lay = adaptive_layout(cam, pose, BAND, AdaptiveConfig(goal="range", max_range_m=40.0), TileConfig(), 640)
    rows = geo.person_height_per_row(cam, pose)
    assert any(s.reason == "ground beyond 40 m" for s in lay.skipped)
    for b in lay.bands:
        assert (rows.range_min_m[b.row0:b.row1] <= 40.0).all()


def test_poseless_frame_falls_back_to_uniform_with_one_warning():
    pose = geo.camera_pose([0, 0, 14.0], pitch_rad=math.radians(-22))
    warnings = []
    tiler = AdaptiveTiler(CAM, lambda f: pose if f % 2 == 0 else None, BAND, AdaptiveConfig(), TileConfig(), 640,
                          warn=warnings.append)
    modes = [tiler.layout(f).mode for f in range(6)]
    assert modes == ["adaptive", "uniform"] * 3
    assert len(warnings) == 1 and "frame 1 has no camera pose" in warnings[0]
    u = tiler.layout(1)
    np.testing.assert_array_equal(u.tiles, uniform_layout(1920, 1080, TileConfig(), 640).tiles)
    s = tiler.summary()
    assert s["frames_uniform_fallback"] == 3 and s["frames_adaptive"] == 3  # each frame laid out once


def test_logistic_fit_recovers_a_known_curve():
    rng = np.random.default_rng(3)
    h = rng.uniform(15, 400, 3000)
    p = 1 / (1 + np.exp(-8.0 * (np.log(h) - np.log(80.0))))
    det = rng.random(len(h)) < p
    h50, k = fit_logistic(h, det)
    assert h50 == pytest.approx(80.0, rel=0.05) and k == pytest.approx(8.0, rel=0.25)
    doc = curve_document([{"height_px": a, "detected": bool(b), "n_keypoints": 10.0} for a, b in zip(h, det)],
                         model="m.pt", model_sha256="ab" * 32, backend="torch", imgsz=640,
                         bin_edges_px=np.geomspace(15, 400, 12), how="synthetic")
    band = band_from_document(doc, "x.json")
    assert band.cut_px == pytest.approx(h50) and band.lo_px == pytest.approx(h50 * math.exp(math.log(9) / k))


def test_shipped_curve_of_the_default_model_is_found():
    from rangebench.detect.backend import default_weights
    from rangebench.detect.curve import find_curve
    from rangebench.runio import file_sha256

    doc, path = find_curve(file_sha256(default_weights()))
    band = band_from_document(doc, path)
    assert 20 < band.cut_px <= band.lo_px < 200  # yolo11n-pose loses people somewhere in 20-200 px
    assert doc["model"] == "yolo11n-pose.pt" and doc["n_samples"] >= 100


@pytest.fixture(scope="module")
def far_person_frame():
    """A 4K frame of the park camera (82 deg diagonal FOV) from 8 m up, 16 deg down, an
    anny avatar standing at 88 m slant range (about 50 px tall) on textured ground.
    Returns (frame, cam, pose, avatar box)."""
    from rangebench.bodies import generate_motion, get_body
    from rangebench.bodies.preview import background
    from rangebench.bodies.rendering import render_character
    from rangebench.render import Light, Renderer

    cam = geo.intrinsics(3840, 2160, dfov_deg=82.0)
    pose = geo.camera_pose([0, 0, 8.0], pitch_rad=math.radians(-16.0))
    anchor = geo.ground_point_at_slant_range(pose, 88.0)
    frame = background(3840, 2160, seed=4, horizon=0.02, path=False)
    posed = get_body("anny").pose(generate_motion("come to me", 1, n_frames=30, fps=30.0), height_m=1.75)
    with Renderer() as r:
        res = render_character(r, posed, 5, anchor, math.radians(200), cam, pose, Light())[0]
    x0, y0, w, h = res.viewport
    a = res.rgba[..., 3:4].astype(np.float32) / 255.0
    sub = frame[y0:y0 + h, x0:x0 + w].astype(np.float32)
    frame[y0:y0 + h, x0:x0 + w] = (res.rgba[..., :3] * a + sub * (1 - a) + 0.5).astype(np.uint8)
    ys, xs = np.nonzero(a[..., 0] > 0.5)
    box = np.array([x0 + xs.min(), y0 + ys.min(), x0 + xs.max() + 1, y0 + ys.max() + 1], float)
    return frame, cam, pose, box


def test_person_at_90m_found_by_adaptive_range_missed_by_uniform(far_person_frame):
    from rangebench.boxes import box_iou
    from rangebench.detect import DetectorConfig, load_detector, sweep_frame
    from rangebench.detect.curve import find_curve
    from rangebench.runio import file_sha256

    frame, cam, pose, box = far_person_frame
    assert 40 <= box[3] - box[1] <= 60  # ~50 px: far below yolo11n-pose's 1x cliff (~97 px)
    det = load_detector(DetectorConfig())
    doc, path = find_curve(file_sha256(det.weights_path))
    band = band_from_document(doc, path)
    tc = TileConfig()

    def found(dets):
        return len(dets) > 0 and float(box_iou(box[None], dets.xyxy_px).max()) >= 0.3

    uniform = sweep_frame(det, frame, tc)
    lay = adaptive_layout(cam, pose, band, AdaptiveConfig(goal="range"), tc, det.cfg.imgsz)
    adaptive = sweep_frame(det, frame, tc, layout=lay)
    assert not found(uniform)
    assert found(adaptive)
    src = adaptive.source[int(np.argmax(box_iou(box[None], adaptive.xyxy_px)))]
    assert ":s" in src and float(src.split(":s")[1].split("+")[0]) > 1  # an upsampled band saw it
    # the uniform grid run as a layout is today's sweep, detection for detection
    part = np.ascontiguousarray(frame[1080:, 1280:])
    part[200:530, 300:420] = _bus_person(330)
    ref = sweep_frame(det, part, tc)
    same = sweep_frame(det, part, tc, layout=uniform_layout(2560, 1080, tc, det.cfg.imgsz))
    assert len(ref) >= 1
    np.testing.assert_array_equal(same.xyxy_px, ref.xyxy_px)
    assert same.source == ref.source


def _bus_person(height_px):
    """ultralytics' bus.jpg person (a real photo), resized to ``height_px`` x 120."""
    import cv2

    bus = cv2.imread(str(__import__("pathlib").Path(__import__("ultralytics").__file__).parent / "assets" / "bus.jpg"))
    return cv2.resize(np.ascontiguousarray(bus[395:870, 228:350, ::-1]), (120, height_px), interpolation=cv2.INTER_AREA)


def test_detector_curve_measures_the_cliff(tmp_path):
    """A small real curve: mannequin avatars at 20 / 60 / 300 px on textured ground,
    the shipped model at 1x: the far one is missed, the near one found with keypoints."""
    from rangebench.bodies.preview import background
    from rangebench.detect import DetectorConfig, load_detector
    from rangebench.detect.curve import write_curve
    from rangebench.evaluate.detector_curve import curve_figure, detector_curve

    det = load_detector(DetectorConfig())
    bg = [background(640, 640, seed=k, horizon=0.001, path=k == 1) for k in range(2)]
    doc = detector_curve(det, n_heights=3, min_px=20, max_px=300, bodies=("mannequin",), intents=("go away",),
                         yaws_deg=(0.0, 180.0), backgrounds=bg)
    by_h = sorted(doc["samples"], key=lambda s: s["height_px"])
    assert len(by_h) == 6
    assert not any(s["detected"] for s in by_h[:2])  # ~20 px
    assert all(s["detected"] and s["n_keypoints"] >= 8 for s in by_h[-2:])  # ~300+ px
    assert by_h[0]["height_px"] < doc["fit"]["h50_px"] < by_h[-1]["height_px"]
    p = write_curve(doc, tmp_path / "curve.json")
    assert band_from_document(__import__("json").loads(p.read_text()), p).cut_px == pytest.approx(doc["fit"]["h50_px"], rel=1e-4)
    assert curve_figure(doc, tmp_path / "curve.png").stat().st_size > 10_000


def test_detector_curve_takes_real_cutouts(tmp_path):
    """The shipped real people are a second kind of sample beside the avatars, on the same
    images for every model: tiny ones missed, large ones found, one figure for all."""
    from rangebench.bodies.preview import background
    from rangebench.detect import DetectorConfig, load_detector
    from rangebench.evaluate.detector_curve import curves_figure, detector_curves, load_cutouts

    det = load_detector(DetectorConfig())
    cutouts = load_cutouts("real")
    assert len(cutouts) >= 2 and all(c.series == "real cutout" for c in cutouts)
    bg = [background(640, 640, seed=k, horizon=0.001, path=False) for k in range(2)]
    a, b = detector_curves([det, det], n_heights=3, min_px=20, max_px=300, bodies=("mannequin",),
                           intents=("go away",), yaws_deg=(0.0, 180.0), backgrounds=bg, cutouts=cutouts,
                           cutout_repeats=1)
    real = [s for s in a["samples"] if s["kind"] == "real cutout"]
    assert len(real) == 3 * len(cutouts) and a["kinds"]["real cutout"]["n_samples"] == len(real)
    assert a["n_samples"] == 6  # the avatar fit is the avatars' alone
    by_h = sorted(real, key=lambda s: s["height_px"])
    assert abs(by_h[0]["height_px"] - 20) < 3 and not any(s["detected"] for s in by_h[:len(cutouts)])
    assert all(s["detected"] for s in by_h[-len(cutouts):])
    assert a["samples"] == b["samples"]  # the same images for both
    assert a["conf"] == det.cfg.conf == 0.25  # the curve names the threshold a detection had to pass
    assert curves_figure([a, b], tmp_path / "both.png").stat().st_size > 10_000
