"""Rerun recording written with viz.recording, read back; figure file."""

import numpy as np
import pytest

from rangebench.camera import camera_pose, intrinsics
from rangebench.errors import RangebenchError
from rangebench.types import PoseDetections
from rangebench.video import VideoWriter
from rangebench.viz import recording as R


def _clip(path, n=5, w=96, h=64):
    with VideoWriter(path, 30, w, h) as vw:
        for i in range(n):
            f = np.zeros((h, w, 3), np.uint8)
            f[:, 10 * i:10 * i + 20] = 200
            vw.write(f)
    return path


def _dets(n, rng):
    return PoseDetections(np.tile([10, 10, 40, 60], (n, 1)), np.full(n, 0.9), rng.uniform(10, 40, (n, 17, 2)),
                          np.full((n, 17), 0.8), np.arange(n), tuple(f"tile:{i}" for i in range(n)))


def test_recording_read_back_and_verify(tmp_path):
    clip = _clip(tmp_path / "clip.mp4")
    cam = intrinsics(96, 64, hfov_deg=70)
    poses = [camera_pose([0, 0.5 * i, 20], pitch_rad=-0.8) for i in range(5)]
    rrd = tmp_path / "out" / "t.rrd"
    rec = R.open_recording(rrd)
    ts = rec.log_video_asset(clip)
    assert len(ts) == 5 and ts[0] == 0 and ts[1] == pytest.approx(1e9 / 30, abs=1)
    rec.log_camera_model(cam)
    rec.log_camera_path(poses, t_s=np.arange(5) / 30)
    rec.log_ground((0, 0), 50, 10)
    rec.log_character_anchors([[0, 30, 0], [5, 40, 0]], ["c0", "c1"], ["avatar", "cutout"])
    rec.log_tile_grid([[0, 0, 64, 64], [32, 0, 96, 64]])
    rng = np.random.default_rng(0)
    counts = [2, 1, 0, 2, 1]
    for f, n in enumerate(counts):
        rec.log_pose_detections(R.DET, f, _dets(n, rng))
        rec.log_ground_truth(f, [[10, 10, 40, 60]], rng.uniform(10, 40, (1, 17, 2)), np.full((1, 17), 2),
                             ["c0 avatar 30.0 m"], [[25, 60]], keys=["c7" if f < 3 else "c8"])
        rec.log_scalar("frame/n_detections", n, frame=f)
    rec.log_scalar("bins_by_range/detection_rate/avatar", 0.9, range_m=10)
    rec.log_bar_chart("detection_rate/avatar", [0.9, np.nan], [0, 10], [10, 10])
    assert rrd.with_name("t.rrd.partial").exists() and not rrd.exists()  # complete only on close
    rec.close()
    assert rrd.exists() and not rrd.with_name("t.rrd.partial").exists()

    ents = R.read_entities(rrd)
    assert ents["/world/camera/image/video"]["rows"] == 1 + 5  # asset + one frame reference per frame
    assert "frame" in ents["/world/camera/image/video"]["timelines"]
    assert ents["/world/camera"]["rows"] == 5 and not ents["/world/camera"]["static"]  # 5 poses
    assert ents["/world/camera/image"]["rows"] == 1 and ents["/world/camera/image"]["static"]  # the pinhole
    assert ents["/world/camera/image/det/boxes"]["rows"] == 5  # boxes or a clear each frame
    # counts 2, 1, 0, 2, 1: slot 0 has points or a clear in every frame; slot 1 points in
    # frames 0 and 3 and one clear after each (frames 1 and 4), nothing in frame 2
    assert ents["/world/camera/image/det/kpts/0"]["rows"] == 5
    assert ents["/world/camera/image/det/kpts/1"]["rows"] == 4
    assert "/world/camera/image/det/kpts/2" not in ents
    assert ents["/world/camera/image/gt/kpts/c7"]["rows"] == 3 + 1  # frames 0-2, cleared in frame 3
    assert ents["/world/camera/image/gt/kpts/c8"]["rows"] == 2
    assert ents["/metrics/frame/n_detections"]["rows"] == 5
    assert ents["/metrics/bins_by_range/detection_rate/avatar"]["timelines"] == ["log_time", "range_m"]
    for static in ("/", "/world", "/world/ground", "/world/characters", "/world/camera/image/tiles",
                   "/metrics/bins/detection_rate/avatar"):
        assert ents[static]["static"], static
    ok, text = R.verify_rrd(rrd)
    assert ok, text
    # labels: keypoint names are not drawn (every keypoint entity has show_labels false)
    # but the annotation context still names the 17 keypoints for hover
    shown = R.component_values(rrd, "Points2D:show_labels")
    kpt_ents = [e for e in ents if "/kpts/" in e]
    assert len(kpt_ents) == 4 and all(e in shown for e in kpt_ents)
    assert all(v == [False] for e in kpt_ents for v in shown[e] if v is not None)
    assert shown["/world/camera/image/gt/feet"][0] == [True]  # the foot point carries the character's one label
    assert R.component_values(rrd, "Boxes2D:show_labels")["/world/camera/image/gt/boxes"][0] == [False]
    ctx = R.component_values(rrd, "AnnotationContext:context")["/"][0]
    names = [k["label"] for k in ctx[0][0]["class_description"]["keypoint_annotations"]]
    assert names[0] == "nose" and names[-1] == "right_ankle" and len(names) == 17
    det_labels = [v for v in R.component_values(rrd, "Boxes2D:labels")["/world/camera/image/det/boxes"] if v]
    assert det_labels[0] == ["0.90", "0.90"]  # detections: the score only


def test_recording_abort_leaves_no_file(tmp_path):
    rrd = tmp_path / "a.rrd"
    rec = R.open_recording(rrd)
    rec.log_ground()
    rec.abort()
    assert not rrd.exists() and not rrd.with_name("a.rrd.partial").exists()


def test_video_asset_errors(tmp_path):
    rec = R.open_recording(tmp_path / "e.rrd")
    with pytest.raises(RangebenchError, match="video file not found"):
        rec.log_video_asset(tmp_path / "missing.mp4")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video at all")
    with pytest.raises(RangebenchError, match="bad.mp4"):
        rec.log_video_asset(bad)
    rec.abort()


def test_park_figure_png(tmp_path):
    from PIL import Image

    from rangebench.viz.figures import park_figure

    bins = []
    for lo, hi, lab in ((0, 10, "0-10"), (10, 20, "10-20"), (20, float("inf"), "20+")):
        for s, r in (("avatar", 1 - lo / 25), ("cutout", 0.9 - lo / 25)):
            bins.append({"bin": lab, "lo_m": lo, "hi_m": hi, "series": s, "n_characters": 3,
                         "detection_rate": r, "detection_rate_ci": [r - 0.1, r + 0.05],
                         "visible_keypoints": 17 * r, "visible_keypoints_ci": [None, None],
                         "intent_accuracy": None, "intent_accuracy_ci": [None, None]})
    fits = {"avatar": {"d50_m": 12.5, "d50_ci_m": [10.0, 16.0], "d90_m": 6.0, "d90_ci_m": [4.0, 8.0],
                       "curve": {"range_m": [2.0, 10.0, 30.0], "p": [0.99, 0.7, 0.05], "lo": [0.9, 0.5, 0.0],
                                 "hi": [1.0, 0.85, 0.2]}},
            "cutout": {"d50_m": None, "d50_bracket_m": [12.0, 25.0]}}
    out = park_figure(tmp_path / "f.png", bins, title="test", subtitle="every 3rd frame evaluated", fits=fits)
    im = Image.open(out)
    assert im.size == (1760, 572)
    # with unmatched detections: a fourth panel
    fp = {"overall": {"unmatched_per_frame": 0.4, "precision": 0.8},
          "bins": [{"bin": "0-10", "unmatched_per_frame": 0.1, "unmatched_per_frame_ci": [0.0, 0.2], "precision": 0.9},
                   {"bin": "20+", "unmatched_per_frame": 0.3, "unmatched_per_frame_ci": [0.1, 0.5],
                    "precision": None}]}
    out = park_figure(tmp_path / "g.png", bins, title="test", unmatched=fp)
    assert Image.open(out).size == (2354, 572)


def test_viewer_env_puts_a_working_ffmpeg_first_on_path():
    import shutil
    import subprocess

    from rangebench.commands.view import viewer_env

    env = viewer_env()
    exe = shutil.which("ffmpeg", path=env["PATH"])
    assert exe is not None and exe.startswith(env["PATH"].split(":")[0])
    out = subprocess.run([exe, "-hide_banner", "-decoders"], capture_output=True, text=True, timeout=60).stdout
    assert " h264 " in out  # the viewer decodes the H.264 AssetVideo with it


def test_character_label_is_one_compact_line():
    from rangebench.viz.eval_recording import character_label

    a = {"character_id": 3, "source": "avatar", "distance_m": 41.6}
    assert character_label(a, None, None) == "c3 avatar 42 m"
    assert character_label(a, 0.814, {"intent_pred": None}) == "c3 avatar 42 m · detected 0.81"
    assert character_label(a, 0.5, {"intent_pred": "go away", "intent": "go away", "c10": 0.8}) == \
        "c3 avatar 42 m · detected 0.50 · go away ✓"
    assert character_label(a, float("nan"), {"intent_pred": "dancing", "intent": "laughing"}) == \
        "c3 avatar 42 m · missed · dancing ✗ (is laughing)"
    assert character_label(a, 0.6, {"intent_pred": None, "intent_abstained": True, "intent": "dancing"}) == \
        "c3 avatar 42 m · detected 0.60 · intent abstained"


def _close_d50_bins():
    bins = []
    for lo, hi, lab in ((0, 25, "0-25"), (25, 50, "25-50"), (50, 75, "50-75"), (75, float("inf"), "75+")):
        for s in ("avatar", "cutout"):
            bins.append({"bin": lab, "lo_m": lo, "hi_m": hi, "series": s})
    return bins


def test_d50_labels_never_overlap():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rangebench.viz.figures import d50_markers

    fig, axes = plt.subplots(1, 3, figsize=(16, 5.2), layout="constrained")  # park_figure's layout
    axes[0].set_xlim(-0.6, 3.6)  # four bins, as park_figure sets it
    texts = d50_markers(axes[0], {"avatar": {"d50_m": 54.0}, "cutout": {"d50_m": 50.2}, "x": {"d50_m": None}},
                        _close_d50_bins())
    fig.draw_without_rendering()
    r = fig.canvas.get_renderer()
    a, b = (t.get_window_extent(r) for t in texts)
    assert [t.get_text() for t in texts] == ["50 m", "54 m"]
    assert a.x0 < b.x1 and b.x0 < a.x1  # side by side they would overlap ...
    assert not a.overlaps(b)  # ... so the second sits above the first
    # far apart ranges stay on the marker line
    fig2, ax2 = plt.subplots(layout="constrained")
    t1, t2 = d50_markers(ax2, {"avatar": {"d50_m": 10.0}, "cutout": {"d50_m": 80.0}}, _close_d50_bins())
    assert t1.xyann == t2.xyann == (4, 6)
    plt.close(fig)
    plt.close(fig2)


def test_park_figure_draws_the_fit_and_its_intervals():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rangebench.viz.figures import _d50_text, d50_markers, fitted_curves

    bins = _close_d50_bins()
    fig, ax = plt.subplots()
    fits = {"avatar": {"d50_m": 55.0, "d50_ci_m": [46.0, 61.0], "d90_m": 40.0, "d90_ci_m": [30.0, 45.0],
                       "curve": {"range_m": [10.0, 50.0, 90.0], "p": [1.0, 0.6, 0.0], "lo": [0.9, 0.4, 0.0],
                                 "hi": [1.0, 0.8, 0.1]}}}
    (line,) = fitted_curves(ax, fits, bins)
    assert list(line.get_xdata()) == pytest.approx([-0.1, 1.5, 2.7]) and list(line.get_ydata()) == [1.0, 0.6, 0.0]
    d50_markers(ax, fits, bins)
    whisker = next(ln for ln in ax.get_lines() if ln.get_gid() == "d50_ci")
    assert list(whisker.get_xdata()) == pytest.approx([1.34, 1.94]) and list(whisker.get_ydata()) == [0.5, 0.5]
    assert any(ln.get_gid() == "d90" for ln in ax.get_lines())
    # the JSON-plain table holds an open last bin as hi_m None: a range there sits inside it
    assert fitted_curves(ax, {"a": {"curve": {"range_m": [80.0, 112.5, 400.0], "p": [0.1] * 3, "lo": [0.0] * 3,
                                              "hi": [0.2] * 3}}}, [dict(b, hi_m=None) if b["hi_m"] == float("inf")
                                                                   else b for b in bins])[0].get_xdata() == \
        pytest.approx([2.5 + 5 / 75, 3.0, 3.5])
    assert _d50_text("avatar", fits) == ", D50 55 m [46, 61]"
    few = {"avatar": dict(fits["avatar"], sequences_for_5m=4, fit={"n_characters": 8})}
    assert _d50_text("avatar", few) == ", D50 55 m [46, 61]; ~4 sequences for +-5 m"
    assert _d50_text("real cutout", {"real cutout": {"d50_m": None, "d50_bracket_m": [57.1, 183.1]}}) == \
        ", D50 not placed (57-183 m)"
    assert _d50_text("a", {"a": {"d50_m": None, "d50_bracket_m": [80.0, None]}}) == ", D50 beyond 80 m"
    plt.close(fig)


def test_few_character_bins_are_hollow():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rangebench.viz.figures import mark_few_bins

    fig, ax = plt.subplots()
    line = mark_few_bins(ax, np.arange(4), np.array([1.0, 0.8, np.nan, 0.3]), np.array([3, 1, 1, 2]), "tab:blue", "o")
    assert list(line.get_xdata()) == [1, 3] and line.get_markerfacecolor() == "white"  # the NaN bin has no marker
    assert mark_few_bins(ax, np.arange(2), np.array([1.0, 0.5]), np.array([3, 4]), "tab:blue", "o") is None
    plt.close(fig)
