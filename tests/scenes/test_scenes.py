"""Scenes: a tiny procedural scene rendered through the real CLI (320x180, 10 frames),
then opened through the Scene API; geometry checked against rangebench.camera."""

import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.helpers.cli import run_cli
from tests.helpers.scenes import park_scene_yaml

TINY = park_scene_yaml("tiny", seed=3, sequence_length=5, n_sequences=2, extent_m=160, texel_m=0.2, n_trees=30,
                       n_benches=3, start_xy_m=(20, 8), speed_mps=1.0, altitude_m=10, pitch_deg=-30,
                       extra="  markers:\n    - {xy_m: [20.5, 19.0], radius_m: 0.5, rgb: [235, 20, 20]}\n")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    cfg = root / "tiny.yaml"
    cfg.write_text(TINY)
    foot = root / "footage"
    t0 = time.perf_counter()
    r = run_cli("scenes", "render", cfg, "--size", "320x180", "--frames", "10", "--out", foot, "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    return {"cfg": cfg, "root": foot, "cli": res, "render_s": time.perf_counter() - t0, "stderr": r.stderr}


@pytest.fixture(scope="module")
def scene(tiny):
    from rangebench.scenes import open_scene

    return open_scene(tiny["cfg"], size=(320, 180), frames=10, root=tiny["root"], progress=False)


def test_render_outputs_and_cache_hit(tiny, scene):
    res = tiny["cli"]
    assert res["n_frames"] == 10 and res["size"] == [320, 180] and res["cached"] is False
    folder = Path(res["folder"])
    assert scene.folder == folder
    for f in ("clip.mp4", "clip.tlog", "camera.json", "scene.json", "world.npz"):
        assert (folder / f).is_file()
    assert not list(folder.parent.glob(".*partial*"))
    # Opened again: the cache is hit, nothing is rendered (scene.json untouched).
    assert scene.rendered_now is False
    mtime = (folder / "scene.json").stat().st_mtime_ns
    from rangebench.scenes import open_scene

    again = open_scene(tiny["cfg"], size=(320, 180), frames=10, root=tiny["root"], progress=False)
    assert again.rendered_now is False
    assert (folder / "scene.json").stat().st_mtime_ns == mtime
    # The CLI also reports the hit.
    r = run_cli("scenes", "render", tiny["cfg"], "--size", "320x180", "--frames", "10", "--out", tiny["root"], "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["cached"] is True
    assert (folder / "scene.json").stat().st_mtime_ns == mtime


def test_decoded_clip_frame_count_and_size(scene):
    from rangebench.video import probe

    info = probe(scene.clip_path)
    assert (info["width_px"], info["height_px"], info["n_frames"]) == (320, 180, 10)
    assert info["codec"] == "h264" and abs(info["fps"] - 30) < 1e-6
    frames = list(scene.frames())
    assert [i for i, _ in frames] == list(range(10))
    assert all(f.shape == (180, 320, 3) and f.dtype == np.uint8 for _, f in frames)
    # Not a flat image: textured ground; consecutive frames differ (the drone moves).
    f0 = frames[0][1].astype(float)
    assert f0[100:, :].std() > 5
    assert np.abs(frames[9][1].astype(float) - f0).mean() > 1


def test_tlog_round_trip_gives_render_poses(scene):
    from rangebench.telemetry import read_tlog

    with np.load(scene.folder / "render_poses.npz") as z:
        R, p = z["R_world_from_cam"], z["position_m"]
    assert len(scene.poses) == 10
    for k, pose in enumerate(scene.poses):
        assert np.abs(pose.R_world_from_cam - R[k]).max() < 1e-12
        assert np.abs(pose.position_m - p[k]).max() < 1e-9
    log = read_tlog(scene.tlog_path)
    assert log.summary()["messages"]["GIMBAL_DEVICE_ATTITUDE_STATUS"] == 10
    # The flight: 10 m up, 30 deg down, 1 m/s north.
    assert abs(scene.poses[0].position_m[2] - 10) < 0.2
    fwd = scene.poses[0].R_world_from_cam[:, 2]
    assert abs(np.degrees(np.arcsin(fwd[2])) + 30) < 0.5
    assert 0.25 < scene.poses[9].position_m[1] - scene.poses[0].position_m[1] < 0.35


def marker_errors(scene, frames, xy=(20.5, 19.0), radius_m=0.5):
    """Per frame: the red marker's centroid in the decoded clip vs (a) the projection of
    its centre through the tlog pose and (b) the centroid of its image predicted by
    rangebench.camera ray casting (4x supersampled; free of the perspective bias)."""
    from rangebench.camera import pixel_to_ground, project

    out = []
    for i, rgb in scene.frames(0, None, 1):
        if i not in frames:
            continue
        f = rgb.astype(np.float32)
        red = f[..., 0] - (f[..., 1] + f[..., 2]) / 2
        uv = project(scene.camera, scene.poses[i], [[xy[0], xy[1], 0.0]]).uv_px[0]
        r = int(np.ceil(radius_m / 0.5 * 12 * scene.camera.width_px / 320)) + 4
        u0, v0 = int(uv[0]) - r, int(uv[1]) - r
        win = red[v0:v0 + 2 * r, u0:u0 + 2 * r]
        w = np.clip(win - 40, 0, None)  # soft threshold: the disc's antialiased edge counts by coverage
        assert w.sum() > 0, f"marker not found in frame {i}"
        vv, uu = np.mgrid[v0:v0 + 2 * r, u0:u0 + 2 * r]
        centroid = np.array([(w * (uu + 0.5)).sum(), (w * (vv + 0.5)).sum()]) / w.sum()
        ss = 4
        U, V = np.meshgrid(np.arange(u0, u0 + 2 * r, 1 / ss) + 0.5 / ss, np.arange(v0, v0 + 2 * r, 1 / ss) + 0.5 / ss)
        g = pixel_to_ground(scene.camera, scene.poses[i], np.stack([U.ravel(), V.ravel()], axis=1))
        inside = np.hypot(g.point_m[:, 0] - xy[0], g.point_m[:, 1] - xy[1]) <= radius_m
        predicted = np.array([U.ravel()[inside].mean(), V.ravel()[inside].mean()])
        out.append((np.linalg.norm(centroid - uv), np.linalg.norm(centroid - predicted)))
    return np.array(out)


def test_marker_projects_through_tlog_poses_within_1px(scene):
    err = marker_errors(scene, {0, 3, 6, 9})
    assert len(err) == 4
    assert err[:, 0].max() < 1.0, err  # vs the projected centre
    assert err[:, 1].max() < 0.5, err  # vs the predicted image of the disc


@pytest.mark.slow
def test_marker_within_1px_at_4k(tmp_path):
    from rangebench.scenes import open_scene

    (tmp_path / "tiny.yaml").write_text(TINY.replace("radius_m: 0.5", "radius_m: 0.3"))
    scene = open_scene(tmp_path / "tiny.yaml", frames=2, root=tmp_path / "f", progress=False)
    assert (scene.camera.width_px, scene.camera.height_px) == (3840, 2160)
    err = marker_errors(scene, {0, 1}, radius_m=0.3)
    assert err[:, 1].max() < 0.5, err
    assert err[:, 0].max() < 1.0, err


def test_ground_classes_and_surfaces_at_known_pixels(scene):
    from rangebench.camera import project
    from rangebench.scenes.world import CLASS_ID

    w = scene.world
    cam, pose = scene.camera, scene.poses[0]
    # Texel centres of known classes that are visible in frame 0 and not under an object.
    n = w.classes.shape[0]
    rr, cc = np.mgrid[0:n:7, 0:n:7]
    xy = np.stack([w.x0_m + (cc.ravel() + 0.5) * w.texel_m, w.ytop_m - (rr.ravel() + 0.5) * w.texel_m], axis=1)
    pts = np.c_[xy, np.zeros(len(xy))]
    pr = project(cam, pose, pts)
    vis = pr.visible
    raw = w.classes[rr.ravel(), cc.ravel()]
    checked = set()
    for cname in ("grass", "path", "marker"):
        sel = np.flatnonzero(vis & (raw == CLASS_ID[cname]))
        assert len(sel), f"no visible {cname} texel"
        got_pts, got_ids = scene.surface_points(0, pr.uv_px[sel])
        ok = (got_ids >= 0) & (got_ids != CLASS_ID["roof"])  # some are hidden behind trees or the pavilion
        assert ok.mean() > 0.5
        # A pixel sees its own texel (or a neighbour across a class border).
        assert (got_ids[ok] == CLASS_ID[cname]).mean() > 0.95
        assert np.abs(got_pts[ok, :2] - pts[sel][ok, :2]).max() < 1e-6
        checked.add(cname)
    # The pavilion roof (4.2 m) is standable, its walls and tree canopies are not.
    b = next(p for p in w.primitives if p.role == "building")
    roof_c = np.array([[b.center_m[0], b.center_m[1], b.half_m[2]]])
    uv = project(cam, pose, roof_c).uv_px
    p, ids = scene.surface_points(0, uv)
    assert ids[0] == CLASS_ID["roof"] and abs(p[0, 2] - 4.2) < 1e-6 and np.abs(p[0, :2] - roof_c[0, :2]).max() < 1e-6
    cy, sy = np.cos(b.yaw_rad), np.sin(b.yaw_rad)
    south_wall = np.array([[b.center_m[0] + sy * b.half_m[1], b.center_m[1] - cy * b.half_m[1], 2.0]])
    p, ids = scene.surface_points(0, project(cam, pose, south_wall).uv_px)
    assert ids[0] == -1 and np.isnan(p[0]).all()
    tree = next(p for p in w.primitives if p.role == "canopy" and project(cam, pose, [p.center_m]).visible[0])
    p, ids = scene.surface_points(0, project(cam, pose, [tree.center_m]).uv_px)
    assert ids[0] == -1
    # A ray above the horizon meets nothing.
    up = project(cam, pose, [pose.position_m + 1000 * np.array([0.0, 1.0, 0.3])]).uv_px
    if up.size and np.isfinite(up).all():
        assert scene.surface_points(0, up)[1][0] == -1
    # The occluder depth of the canopy centre pixel is the distance to its front surface.
    uv = project(cam, pose, [tree.center_m]).uv_px[0]
    x0, y0 = int(uv[0]) - 2, int(uv[1]) - 2
    d = scene.occluder_depth(0, (x0, y0, 5, 5))
    depth_c = pose.world_to_cam([tree.center_m])[0, 2]
    assert d.shape == (5, 5) and np.isfinite(d).all()
    assert depth_c - tree.half_m[0] * 1.3 < d[2, 2] < depth_c
    mk = project(cam, pose, [[20.5, 19.0, 0.0]]).uv_px[0]  # open ground around the marker
    assert np.isinf(scene.occluder_depth(0, (int(mk[0]) - 1, int(mk[1]) - 1, 3, 3))).all()
    # Allowed mask: the roof and open lawn yes, water/sky/canopy no.
    m = scene.allowed_mask(0, downscale=4)
    assert m.shape == (45, 80) and 0.3 < m.mean() < 0.95
    assert scene.ground_class_at_world([[b.center_m[0], b.center_m[1]]])[0] == CLASS_ID["building"]
    assert scene.ground_class_at_world([[1e4, 0]])[0] == -1
    assert {"mean_rgb", "std_rgb", "noise_sigma_dn", "blur_sigma_px"} <= set(scene.color_stats())
    # Depth map: ground cells at their plane depth, object cells nearer.
    dm = scene.depth_map(0, downscale=4)
    pts, ids = scene.surface_points(0, scene.grid_uv(4))
    ground = (ids >= 0) & (ids != CLASS_ID["roof"])
    want = pose.world_to_cam(pts[ground])[:, 2]
    assert dm.shape == (45, 80) and np.abs(dm.ravel()[ground] - want).max() < 1e-4  # float32
    tc = project(cam, pose, [tree.center_m]).uv_px[0] // 4
    assert dm[int(tc[1]), int(tc[0])] < pose.world_to_cam([tree.center_m])[0, 2]
    meshes = scene.occluder_meshes()
    assert {len(m.faces) > 0 for m in meshes} == {True} and len(meshes) == 4  # canopy, trunk, bench, building


def test_user_footage_from_clip_tlog_and_mask(tmp_path, scene):
    from rangebench.errors import RangebenchError
    from rangebench.scenes import open_scene

    mask = np.zeros((180, 320), np.uint8)
    mask[60:] = 1
    cv2.imwrite(str(tmp_path / "mask.png"), mask)
    cfg = tmp_path / "mine.yaml"

    def write(**over):
        d = {"clip": str(scene.clip_path), "telemetry": str(scene.tlog_path), "mask": "mask.png", "offset": 0.0,
             "w": 320, "h": 180}
        d.update(over)
        cfg.write_text(f"""
name: mine
kind: user
camera: {{width_px: {d['w']}, height_px: {d['h']}, dfov_deg: 82.0}}
sequence_length: 5
allowed_classes: [paved]
user:
  clip: {d['clip']}
  telemetry: {d['telemetry']}
  time_offset_s: {d['offset']}
  ground: {{mask_image: {d['mask']}, classes: {{0: other, 1: paved}}}}
""")
        return cfg

    u = open_scene(write())
    assert (u.n_frames, u.camera.width_px, u.n_sequences) == (10, 320, 2)
    assert abs(u.camera.fx - scene.camera.fx) < 1e-9
    # Same flight, origin at the first fix: relative motion identical to the render poses.
    for k in (0, 9):
        a = u.poses[k].position_m - u.poses[0].position_m
        b = scene.poses[k].position_m - scene.poses[0].position_m
        assert np.abs(a - b).max() < 1e-3
    pts, ids = u.surface_points(0, [[160, 170], [160, 10], [160, 61]])
    assert list(ids) == [1, 0, 1] and abs(pts[0, 2]) < 1e-9
    am = u.allowed_mask(0, 4)
    assert am.shape == (45, 80) and am[20:].all() and not am[:10].any()
    assert u.occluder_meshes() == [] and np.isinf(u.occluder_depth(0, (0, 0, 3, 3))).all()
    with pytest.raises(RangebenchError, match=r"small\.png: mask is 100x50, the clip is 320x180"):
        cv2.imwrite(str(tmp_path / "small.png"), np.zeros((50, 100), np.uint8))
        open_scene(write(mask="small.png"))
    with pytest.raises(RangebenchError, match="telemetry covers"):
        open_scene(write(offset=5.0))
    with pytest.raises(RangebenchError, match=r"nothere\.mp4: video file not found"):
        open_scene(write(clip=str(tmp_path / "nothere.mp4")))
    (tmp_path / "junk.mp4").write_bytes(b"not a video at all" * 50)
    with pytest.raises(RangebenchError, match="junk.mp4"):
        open_scene(write(clip=str(tmp_path / "junk.mp4")))


def test_classical_segmenter_labels_paved_and_grass():
    from rangebench.scenes.user import classical_segment

    rng = np.random.default_rng(0)
    img = np.zeros((120, 200, 3), np.float32)
    img[:, :100] = (128, 126, 122)  # smooth grey pavement
    img[:, 100:] = (70, 110, 45)  # green lawn
    img[:30] = rng.uniform(0, 255, (30, 200, 3))  # busy texture (cars, clutter)
    img = np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
    lab = classical_segment(img)
    assert (lab[50:, 10:90] == 1).mean() > 0.95
    assert (lab[50:, 110:190] == 2).mean() > 0.95
    assert (lab[:25] == 0).mean() > 0.9


@pytest.mark.parametrize("text, match", [
    ("name: x\ncamera: {width_px: 100, height_px: 50, hfov_deg: wide}\nprocedural: {}\n",
     r"bad\.yaml: camera\.hfov_deg: expected .*got 'wide'"),
    ("name: x\ncamera: {width_px: 100, height_px: 50, hfov_deg: 70, dfov_deg: 80}\nprocedural: {}\n",
     r"bad\.yaml: camera: expected give exactly one of hfov_deg, dfov_deg or fx"),
    ("name: x\ncamera: {width_px: 100, height_px: 50, hfov_deg: 70}\nprocedural: {flight: {altitude_m: [0.2, 5]}}\n",
     r"bad\.yaml: procedural\.flight\.altitude_m: expected altitudes must be within"),
    ("name: x\ncamera: {width_px: 100, height_px: 50, hfov_deg: 70}\nprocedural: {colour: red}\n",
     r"bad\.yaml: procedural\.colour: unknown field"),
    ("name: x\nprocedural: {}\n", r"bad\.yaml: camera: missing"),
    ("name: x\ncamera: {width_px: 100, height_px: 50, hfov_deg: 70}\nkind: user\n",
     r"bad\.yaml: .*a user scene needs a 'user' section"),
    ("name: x\ncamera: [1, 2\n", r"bad\.yaml: not valid YAML at line"),
    ("- just\n- a list\n", r"bad\.yaml: expected a mapping"),
])
def test_bad_configs_give_one_line(tmp_path, text, match):
    from rangebench.errors import RangebenchError
    from rangebench.scenes import load_scene_config

    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(RangebenchError, match=match) as e:
        load_scene_config(p)
    assert "\n" not in str(e.value)


def test_cli_list_and_errors(tmp_path):
    r = run_cli("scenes", "list", "--json", "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    names = {s["name"]: s for s in json.loads(r.stdout)["scenes"]}
    assert {"park", "resort"} <= set(names)
    assert names["park"]["kind"] == "procedural" and names["park"]["rendered"] is False
    r = run_cli("scenes", "render", "nosuchscene", "--json")
    assert r.returncode == 1 and "scene config not found" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("scenes", "render", "park", "--size", "big")
    assert r.returncode == 1 and "--size: expected WIDTHxHEIGHT" in r.stderr


def test_shipped_scene_flights_cover_the_distance_bins():
    """Park: over the clip the frame's allowed ground spans < 20 m to > 200 m slant range;
    resort: 5-65 m is inside the frame. Checked on the configured flights (no render)."""
    from rangebench import camera
    from rangebench.scenes import load_scene_config
    from rangebench.scenes.procedural import flight_samples

    for name, lo, hi in (("park", 20.0, 200.0), ("resort", 5.0, 65.0)):
        cfg = load_scene_config(name)
        cam = cfg.camera.model().scaled(384, 216)
        ref = camera.GeoReference(cfg.geo.lat_deg, cfg.geo.lon_deg)
        n = cfg.n_frames
        samples = flight_samples(cfg, n, ref)[:: 15]
        near, far = np.inf, 0.0
        for s in samples:
            pose = camera.pose_from_telemetry(s, ref)
            hit = camera.pixel_to_ground(cam, pose, [[192, 215.5], [192, 0.5], [192, 20]])
            near = min(near, np.nanmin(hit.slant_range_m))
            far = max(far, np.nanmax(np.where(hit.hit, hit.slant_range_m, np.inf)))
        assert near < lo and far > hi, (name, near, far)
        alts = [s.rel_alt_m for s in samples]
        if name == "park":
            assert 7.5 <= min(alts) and max(alts) <= 25


def test_user_footage_with_dji_srt_and_classical_segmenter(tmp_path, tiny, scene):
    """The rendered clip with a DJI-style SRT (position + gimbal angles per frame)
    instead of the tlog: the poses agree with the render poses; the classical segmenter
    gives labels at the clip's size; `scenes info` checks the scene from the CLI."""
    from rangebench import camera
    from rangebench.scenes import load_scene_config, open_scene
    from rangebench.scenes.procedural import flight_samples

    cfg = load_scene_config(tiny["cfg"])
    ref = camera.GeoReference(cfg.geo.lat_deg, cfg.geo.lon_deg)
    blocks = []
    for i, s in enumerate(flight_samples(cfg, 10, ref)):
        R = camera.quat_to_R(s.gimbal_q_wxyz)
        roll, pitch, yaw = (np.degrees(a) for a in camera.R_to_euler(R))
        t0, t1 = i / 30, (i + 1) / 30

        def ts(t):
            return f"00:00:{int(t):02d},{round((t % 1) * 1000):03d}"
        blocks.append(f"{i + 1}\n{ts(t0)} --> {ts(t1)}\n<font size=\"28\">FrameCnt: {i + 1}, DiffTime: 33ms\n"
                      f"[iso: 100] [shutter: 1/1000.0] [fnum: 1.7] [focal_len: 24.00] [latitude: {s.lat_deg:.7f}] "
                      f"[longitude: {s.lon_deg:.7f}] [rel_alt: {s.rel_alt_m:.3f} abs_alt: 418.000] "
                      f"[gb_yaw: {yaw:.3f} gb_pitch: {pitch:.3f} gb_roll: {roll:.3f}] </font>\n")
    (tmp_path / "DJI_0001.SRT").write_text("\n".join(blocks))
    y = tmp_path / "dji.yaml"
    y.write_text(f"""
name: dji
kind: user
camera: {{dfov_deg: 82.0}}
sequence_length: 5
allowed_classes: [paved, grass]
user:
  clip: {scene.clip_path}
  telemetry: DJI_0001.SRT
  ground: {{segmenter: classical}}
""")
    u = open_scene(y)
    assert u.tlog_path is None and u.n_frames == 10
    for k in (0, 5):  # frame 9 is at the SRT's last start time only within its rounding
        a, b = u.poses[k], scene.poses[k]
        assert np.abs((a.position_m - u.poses[0].position_m) - (b.position_m - scene.poses[0].position_m)).max() < 0.02
        assert abs(a.position_m[2] - b.position_m[2]) < 0.01
        assert np.abs(a.R_world_from_cam - b.R_world_from_cam).max() < 1e-3
    labels = u.class_map(0)
    assert labels.shape == (180, 320) and set(np.unique(labels)) <= {0, 1, 2}
    assert (labels == 2).mean() > 0.2  # the lawn is found
    r = run_cli("scenes", "info", y, "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["kind"] == "user" and info["n_frames"] == 10 and info["size"] == [320, 180]
    assert info["ground_classes"] == {"0": "other", "1": "paved", "2": "grass"}
    r = run_cli("scenes", "info", tiny["cfg"], "--size", "320x180", "--frames", "10", "--out", tiny["root"], "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["color_stats"]["noise_sigma_dn"] == 2.0
    r = run_cli("scenes", "info", tiny["cfg"], "--size", "640x360", "--out", tiny["root"])
    assert r.returncode == 1 and "not rendered yet" in r.stderr


def test_render_progress_lines_without_a_terminal(tiny):
    """stderr of the CLI is a pipe here: the render prints plain progress lines (10 frames: one per 10 %)."""
    lines = [ln for ln in tiny["stderr"].splitlines() if ln.startswith("render tiny 320x180:")]
    assert lines[0] == "render tiny 320x180: 0/10 frames (0%)"
    assert len(lines) == 1 + 10 + 1, tiny["stderr"]
    assert "ETA" in lines[5] and lines[-1].startswith("render tiny 320x180: done 10/10 frames in ")
