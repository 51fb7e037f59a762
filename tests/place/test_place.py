"""place: a tiny real placement run (procedural park at 384x216, mannequin bodies) checked
against the composite it wrote, the geometry, COCO tools, determinism and resume; plus
compositing units (canopy occlusion, cutout billboards) and option errors."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from rangebench import protocols
from tests.helpers.cli import run_cli
from tests.helpers.golden_runs import GOLDEN_RESORT
from tests.helpers.scenes import TINY_PARK

SIZE = (384, 216)
CUTOUT_SEED = int(os.environ.get("CUTOUT_SEED", 2))  # a seed whose cutout lands near (~22 px tall)


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    root = tmp_path_factory.mktemp("place")
    (root / "tinypark.yaml").write_text(TINY_PARK)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RANGEBENCH_FOOTAGE", str(root / "footage"))
        yield root


def _cfg(env, **kw):
    from rangebench.place import PlaceConfig

    base = dict(scene=str(env / "tinypark.yaml"), seed=1, sequences=1, characters=3, cutouts=0, body="mannequin",
                size=SIZE)
    base.update(kw)
    return PlaceConfig(**base)


@pytest.fixture(scope="module")
def tiny_run(env):
    from rangebench.place.run import run_place

    seen = []

    def debug(frame, src, out, pairs, drawn):
        seen.append((frame, src.copy(), out.copy(), [p.character_id for p, _ in pairs], drawn))

    res = run_place(_cfg(env), env / "run_a", show_progress=False, debug=debug, protocol=protocols.for_scene)
    return {"res": res, "folder": env / "run_a", "frames": seen}


def _gt(folder):
    return json.loads((folder / "ground_truth.json").read_text())


def test_run_folder_contents_and_counts(tiny_run):
    f, res = tiny_run["folder"], tiny_run["res"]
    for name in ("config.yaml", "manifest.json", "camera.json", "poses.npz", "composite.mp4", "ground_truth.json",
                 "placements.json", "place.rrd"):
        assert (f / name).exists(), name
    assert not (f / ".segments").exists()
    import yaml

    conf = yaml.safe_load((f / "config.yaml").read_text())
    assert conf["scene_config"].endswith("tinypark.yaml") and conf["body"] == "mannequin" and conf["size"] == list(SIZE)
    man = json.loads((f / "manifest.json").read_text())
    assert man["protocol"] == "park" and man["seed"] == 1 and man["sequences"] == [
        {"index": 0, "frame_start": 0, "frame_stop": 6}] and man["timings"]["frames_per_s"] > 0
    from rangebench.video import probe

    info = probe(f / "composite.mp4")
    assert (info["n_frames"], info["width_px"], info["height_px"]) == (6, *SIZE)
    assert res["counts"] == {"avatar": 3, "cutout": 0}
    assert sum(b["total"] for b in res["per_bin"].values()) == 3
    pl = json.loads((f / "placements.json").read_text())["placements"]
    assert len(pl) == 3 and len({p["intent"] for p in pl}) == 3  # balanced: no intent twice before all ten
    # stratified: three characters land in three different distance bins
    from rangebench.place.config import bin_index

    assert len(set(bin_index([p["mean_distance_m"] for p in pl]).tolist())) == 3


def test_gt_box_is_box_of_composited_alpha(tiny_run):
    from rangebench.place.blend import box_of

    gt = _gt(tiny_run["folder"])
    by = {(a["image_id"], a["character_id"]): a for a in gt["annotations"]}
    n = 0
    for frame, src, out, cids, drawn in tiny_run["frames"]:
        for cid, d in zip(cids, drawn):
            box = box_of(d.alpha, d.viewport)
            if box is None:
                continue
            x, y, w, h = by[(frame, cid)]["bbox"]
            assert np.allclose([x, y, x + w, y + h], box, atol=2.0)
            # the character really is in the composite there: pixels changed inside its box
            x0, y0, x1, y1 = (int(v) for v in box)
            diff = np.abs(out[y0:y1, x0:x1].astype(int) - src[y0:y1, x0:x1].astype(int)).max(axis=2)
            assert (diff > 8).mean() > 0.2
            n += 1
    assert n >= 12


def test_foot_ray_hits_ground_at_distance(tiny_run):
    from rangebench import camera
    from rangebench.types import CameraModel, CameraPose

    f = tiny_run["folder"]
    cam = CameraModel.from_dict(json.loads((f / "camera.json").read_text()))
    poses = np.load(f / "poses.npz")
    for a in _gt(f)["annotations"]:
        i = a["image_id"]
        pose = CameraPose(poses["R_world_from_cam"][i], poses["position_m"][i])
        hit = camera.pixel_to_ground(cam, pose, [a["foot_px"]])
        assert hit.hit[0]
        assert hit.slant_range_m[0] == pytest.approx(a["distance_m"], rel=1e-3)
        assert hit.ground_range_m[0] == pytest.approx(a["ground_range_m"], rel=1e-3)
        assert a["altitude_m"] == pytest.approx(poses["position_m"][i][2], abs=1e-3)


def test_pycocotools_loads_ground_truth(tiny_run):
    from pycocotools.coco import COCO

    path = tiny_run["folder"] / "ground_truth.json"
    coco = COCO(str(path))
    assert len(coco.getImgIds()) == 6
    anns = coco.loadAnns(coco.getAnnIds(catIds=[1]))
    assert len(anns) == 18  # 3 characters in all 6 frames
    for a in anns:
        assert len(a["keypoints"]) == 51 and a["num_keypoints"] == sum(v > 0 for v in a["keypoints"][2::3])
        # fits_in_tile is not stored: eval computes it against the tiles it sweeps (evaluate.tile_fit)
        assert a["source"] == "avatar" and "fits_in_tile" not in a
    assert coco.loadCats(1)[0]["skeleton"][0] == [16, 14]


def test_same_seed_same_ground_truth_bytes(env, tiny_run):
    from rangebench.place.run import run_place

    run_place(_cfg(env), env / "run_b", show_progress=False, protocol=protocols.for_scene)
    assert (env / "run_b" / "ground_truth.json").read_bytes() == (tiny_run["folder"] / "ground_truth.json").read_bytes()
    other = run_place(_cfg(env, seed=2), env / "run_c", show_progress=False, protocol=protocols.for_scene)
    assert (env / "run_c" / "ground_truth.json").read_bytes() != (tiny_run["folder"] / "ground_truth.json").read_bytes()
    assert other["counts"]["avatar"] == 3


def test_resume_after_kill_gives_same_output(env):
    from rangebench.place.run import run_place
    from rangebench.video import iter_frames

    class Killed(Exception):
        pass

    def kill(index):
        raise Killed(index)

    cfg = _cfg(env, sequences=2, characters=2, seed=5)
    full = env / "full"
    run_place(cfg, full, show_progress=False, protocol=protocols.for_scene)
    part = env / "resumed"
    with pytest.raises(Killed):
        run_place(cfg, part, show_progress=False, on_sequence_done=kill, protocol=protocols.for_scene)
    assert (part / ".segments" / "seq_0000.json").exists() and not (part / ".segments" / "seq_0001.json").exists()
    assert not (part / "composite.mp4").exists() and not (part / "ground_truth.json").exists()
    assert not list(part.rglob("*.partial"))
    done = []
    run_place(cfg, part, show_progress=False, on_sequence_done=done.append, protocol=protocols.for_scene)
    assert done == [1]  # resumed at the next unfinished sequence
    assert (part / "ground_truth.json").read_bytes() == (full / "ground_truth.json").read_bytes()
    a = [f for _, f in iter_frames(full / "composite.mp4")]
    b = [f for _, f in iter_frames(part / "composite.mp4")]
    assert len(a) == len(b) == 12
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    # a different option set may not resume into this folder
    from rangebench.errors import RangebenchError

    with pytest.raises(RangebenchError, match="other options"):
        run_place(_cfg(env, sequences=2, characters=3, seed=5), part, show_progress=False, protocol=protocols.for_scene)


def test_canopy_occlusion_lowers_visible_box(env):
    """The same rendered avatar with and without a canopy in front of its upper body."""
    from rangebench import camera
    from rangebench.bodies import generate_motion, get_body
    from rangebench.place.blend import FootageLook
    from rangebench.place.characters import AvatarCharacter
    from rangebench.place.compose import compose_frame
    from rangebench.render import Light, Renderer
    from rangebench.types import Placement

    cam = camera.intrinsics(320, 240, hfov_deg=60)
    pose = camera.camera_pose([0, 0, 5], pitch_rad=np.radians(-20))
    posed = get_body("mannequin").pose(generate_motion("dancing", 0, n_frames=4), height_m=1.75)
    p = Placement(0, "avatar", "m", "dancing", (0.0, 12.0, 0.0), np.pi, 0, 0, 4)
    with Renderer() as r:
        layer = AvatarCharacter(p, posed, r, Light()).layer(0, cam, pose)
    bg = np.full((240, 320, 3), 90, np.uint8)
    look = FootageLook(noise_sigma=0.0)
    _, (free,) = compose_frame(bg, cam, pose, [layer], None, (0.3, 0.5, -0.8), look, np.random.default_rng(0))
    y_mid = (free.xyxy_px[1] + free.xyxy_px[3]) / 2

    def canopy(vp, max_depth_m=None):  # foliage 4 m in front of the character over the upper image rows
        x0, y0, w, h = vp
        rows = np.arange(y0, y0 + h)[:, None] + np.zeros((1, w))
        return np.where(rows < y_mid, 8.0, np.inf).astype(np.float32)

    out, (hidden,) = compose_frame(bg, cam, pose, [layer], canopy, (0.3, 0.5, -0.8), look, np.random.default_rng(0))
    assert hidden.xyxy_px[1] >= y_mid - 2 > free.xyxy_px[1] + 5  # top of the visible box moved down
    assert hidden.xyxy_px[3] == pytest.approx(free.xyxy_px[3], abs=1)  # feet still visible
    assert 0.3 < hidden.occluded_fraction < 0.8
    assert (hidden.kpt_vis[:5] == 1).all()  # head keypoints: in the image, occluded


def test_cutout_billboard_feet_on_anchor_and_scaled():
    from rangebench.place.blend import billboard, box_of

    src = np.zeros((200, 80, 4), np.uint8)
    src[20:180, 25:55] = (200, 60, 60, 255)  # a 160 px tall person, feet at y = 180
    kp = np.zeros((17, 3))
    kp[:, :2] = [40, 100]
    kp[15], kp[16] = (35, 178, 1), (45, 178, 1)
    bb = billboard(src, kp, (40, 180), 160.0, (300.5, 400.0), (0.0, -40.0), 0.25, soften_px=0.0,
                   width_px=640, height_px=480)
    box = box_of(bb.alpha, bb.viewport)
    assert box[3] == pytest.approx(400.0, abs=1) and box[1] == pytest.approx(360.0, abs=1)  # 40 px tall, feet on anchor
    assert (box[2] - box[0]) == pytest.approx(30 * 0.25, abs=1.5)
    assert bb.keypoints_px[15] == pytest.approx([300.5 - 5 * 0.25, 400 - 2 * 0.25], abs=1e-6)


def test_bad_options_and_no_allowed_ground(env):
    r = run_cli("place", "--characters", "3", "--cutouts", "4")
    assert r.returncode == 1 and "--cutouts: expected 0..3" in r.stderr
    r = run_cli("place", "--body", "robot")
    assert r.returncode == 1 and "--body: expected one of anny, mannequin, smplx" in r.stderr
    r = run_cli("place", "--size", "big")
    assert r.returncode == 1 and "--size: expected WIDTHxHEIGHT" in r.stderr
    r = run_cli("place", "--scene", env / "nothere.yaml")
    assert r.returncode == 1 and "nothere.yaml" in r.stderr and "Traceback" not in r.stderr
    from rangebench.errors import RangebenchError
    from rangebench.place.run import run_place
    from rangebench.scenes import open_scene

    scene = open_scene(str(env / "tinypark.yaml"), size=SIZE, frames=6, progress=False)
    scene.allowed_ids = np.array([], np.int64)  # a scene whose allowed classes do not occur
    with pytest.raises(RangebenchError, match="no placement-allowed ground"):
        run_place(_cfg(env), env / "none", show_progress=False, scene=scene, protocol=protocols.for_scene)
    with pytest.raises(RangebenchError, match="sequences: the clip holds 1 sequences"):
        run_place(_cfg(env, sequences=3), env / "none", show_progress=False, scene=scene, protocol=protocols.for_scene)
    assert not (env / "none").exists()


def test_recording_has_video_gt_and_anchors(tiny_run):
    from rangebench.viz.recording import read_entities

    e = read_entities(tiny_run["folder"] / "place.rrd")
    assert e["/world/camera/image/video"]["rows"] == 7  # asset + 6 frame references
    assert e["/world/camera/image/gt/boxes"]["rows"] == 6
    assert e["/world/camera"]["rows"] == 6
    assert "/world/characters" in e and "/world/camera/image/gt/kpts/2" in e


# the golden Resort scene with a wide lens (82 deg) and its own name
TINY_RESORT = GOLDEN_RESORT.replace("name: goldenresort", "name: tinyresort").replace("dfov_deg: 40.0", "dfov_deg: 82.0")
assert "dfov_deg: 82.0" in TINY_RESORT


def test_resort_one_subject_per_clip_sweeps_distance(env):
    from rangebench.place.run import run_place

    (env / "tinyresort.yaml").write_text(TINY_RESORT)
    res = run_place(_cfg(env, scene=str(env / "tinyresort.yaml"), size=(320, 180),
                         protocol_options={"resort": {"intents": 2, "seconds": 0.4}}),
                    env / "resort", show_progress=False, protocol=protocols.for_scene)
    f = env / "resort"
    m = json.loads((f / "manifest.json").read_text())
    assert m["protocol"] == "resort" and [c["frame_offset"] for c in m["clips"]] == [0, 12]
    assert all((f / c["file"]).exists() for c in m["clips"]) and not (f / "composite.mp4").exists()
    assert len({c["intent"] for c in m["clips"]}) == 2
    gt = _gt(f)
    assert sorted(im["id"] for im in gt["images"]) == list(range(24))
    for k, c in enumerate(m["clips"]):
        d = [a["distance_m"] for a in sorted(gt["annotations"], key=lambda a: a["image_id"]) if a["character_id"] == k]
        assert len(d) == 12
        lo, hi = (d[0], d[-1]) if c["direction"] == "away" else (d[-1], d[0])
        assert lo < 12 and hi > 40 and np.all(np.diff(d) > 0 if c["direction"] == "away" else np.diff(d) < 0)
    assert np.load(f / "poses.npz")["position_m"].shape == (24, 3)
    assert res["clips"][1]["direction"] == "toward"


def test_cutout_in_a_run_stands_on_its_anchor(env):
    import cv2

    from rangebench.bodies.cutout import save_cutout
    from rangebench.place.run import run_place

    frames, kps = [], []
    for t in range(4):  # a drawn person 150 px tall: body, head, a waving arm
        f = np.zeros((170, 70, 4), np.uint8)
        cv2.rectangle(f, (22, 40), (48, 160), (60, 70, 160, 255), -1)
        cv2.circle(f, (35, 28), 12, (200, 160, 130, 255), -1)
        cv2.line(f, (48, 50), (62, 20 + 5 * t), (200, 160, 130, 255), 4)
        frames.append(f)
        k = np.zeros((17, 3))
        k[:, :2], k[:, 2] = (35, 90), 0.9
        k[15], k[16] = (30, 158, 0.9), (40, 158, 0.9)
        kps.append(k)
    folder = save_cutout(env / "cutouts" / "drawn", frames, np.array(kps),
                         {"intent": "go away", "height_m": 1.7, "fps": 30, "source": "drawn by the test"})
    cut = [{"name": "drawn", "path": str(folder), "intent": "go away", "height_m": 1.7}]
    run_place(_cfg(env, characters=2, cutouts=1, seed=CUTOUT_SEED), env / "withcut", show_progress=False, cutouts=cut, protocol=protocols.for_scene)
    anns = [a for a in _gt(env / "withcut")["annotations"] if a["source"] == "cutout"]
    assert len(anns) == 6 and all(a["intent"] == "go away" for a in anns)
    for a in anns:
        x, y, w, h = a["bbox"]
        assert y + h == pytest.approx(a["foot_px"][1], abs=2.0)  # feet on the anchor pixel
        assert x <= a["foot_px"][0] <= x + w
        assert abs(h - a["pixel_height"]) <= max(3.0, 0.25 * a["pixel_height"])  # scaled from height and range
        assert a["keypoints"][15 * 3 + 1] == pytest.approx(a["foot_px"][1], abs=1.5)  # ankles moved with the pixels


def test_cli_json_summary(env):
    r = run_cli("place", "--scene", env / "tinypark.yaml", "--size", "384x216", "--sequences", "1", "--characters", "2",
                "--cutouts", "0", "--body", "mannequin", "--seed", "1", "--out", env / "cli", "--json",
                env={"RANGEBENCH_FOOTAGE": str(env / "footage")})
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)  # exactly one JSON object on stdout
    assert out["run"] == str(env / "cli") and out["counts"] == {"avatar": 2, "cutout": 0}
    assert sum(v["total"] for v in out["per_bin"].values()) == 2 and "10-20" in out["per_bin"]
    assert out["n_annotations"] == 12 and (env / "cli" / "manifest.json").exists()
    again = run_cli("place", "--scene", env / "tinypark.yaml", "--size", "384x216", "--sequences", "1", "--characters",
                    "2", "--cutouts", "0", "--body", "mannequin", "--seed", "1", "--out", env / "cli", "--json",
                    env={"RANGEBENCH_FOOTAGE": str(env / "footage")})
    assert again.returncode == 0 and json.loads(again.stdout)["n_annotations"] == 12  # finished: returns at once


def test_default_run_places_real_static_cutouts(env):
    """Without ``cutouts=``, place draws from the shipped real cutouts: the ground truth and
    placements.json name their series, keep them static with no intent, and record both
    view elevations."""
    from rangebench.place.run import run_place

    run_place(_cfg(env, characters=3, cutouts=2, seed=CUTOUT_SEED), env / "real", show_progress=False, protocol=protocols.for_scene)
    gt = _gt(env / "real")["annotations"]
    cut = [a for a in gt if a["source"] == "cutout"]
    assert cut and all(a["series"] == "real cutout" and a["static"] and a["intent"] is None for a in cut)
    assert all(a["source_view_elevation_deg"] == 0.0 for a in cut)
    assert all(a["series"] == "avatar" and "source_view_elevation_deg" not in a for a in gt if a["source"] == "avatar")
    for a in gt:  # the camera's elevation seen from the foot point, from the recorded geometry
        assert a["view_elevation_deg"] == pytest.approx(np.degrees(np.arctan2(a["altitude_m"], a["ground_range_m"])),
                                                        abs=0.01)
    pl = json.loads((env / "real" / "placements.json").read_text())["placements"]
    static = [p for p in pl if p["source"] == "cutout"]
    assert len(static) == 2 and all(p["static"] and p["intent"] is None and "not scored for intent" in p["intent_note"]
                                    for p in static)
    assert {p["cutout"] for p in static} <= {d.name for d in (Path(__file__).parents[2] / "avatars" / "cutouts").iterdir()
                                             if d.name.startswith("real_")}
    man = json.loads((env / "real" / "manifest.json").read_text())
    assert man["series_counts"] == {"real cutout": 2, "avatar": 1}


def test_motion_folder_drives_avatars_and_ground_truth(env, tiny_run):
    """``--motions DIR``: avatars play the folder's clips (a real CMU salsa BVH here) and
    the ground truth follows those bodies, not the procedural library's."""
    import shutil
    from pathlib import Path

    from rangebench.place.run import run_place

    folder = env / "mocap"
    folder.mkdir()
    src = Path(__file__).resolve().parents[2] / "avatars" / "motions" / "cmu-salsa" / "61_05.bvh.gz"
    shutil.copy(src, folder / "dancing_salsa.bvh.gz")
    run_place(_cfg(env, motions=str(folder)), env / "run_mocap", show_progress=False, protocol=protocols.for_scene)
    pl = json.loads((env / "run_mocap" / "placements.json").read_text())["placements"]
    assert [p["intent"] for p in pl] == ["dancing"] * 3
    gt, base = _gt(env / "run_mocap"), _gt(tiny_run["folder"])
    kp = {(a["image_id"], a["character_id"]): np.reshape(a["keypoints"], (17, 3)) for a in gt["annotations"]}
    kb = {(a["image_id"], a["character_id"]): np.reshape(a["keypoints"], (17, 3)) for a in base["annotations"]}
    same = [k for k in kp if k in kb]
    assert same and all(kp[k][:, 2].sum() > 0 for k in kp)
    # same seed, same anchors: only the motion differs, so the keypoints do
    assert max(np.abs(kp[k][:, :2] - kb[k][:, :2]).max() for k in same) > 1.0


def test_resort_motion_folder_picks_the_clips_intents_and_drives_the_subject(env):
    """``place --motions DIR`` on a Resort scene: the clips' intents are the folder's, and
    the subject plays the folder's clip (a real CMU salsa BVH), not a procedural one."""
    import shutil
    from pathlib import Path

    from rangebench.bodies.motions import generate_motion, save_motion
    from rangebench.errors import RangebenchError
    from rangebench.place.run import run_place

    (env / "tinyresort.yaml").write_text(TINY_RESORT)
    salsa, proc = env / "resort_salsa", env / "resort_proc"
    salsa.mkdir()
    proc.mkdir()
    src = Path(__file__).resolve().parents[2] / "avatars" / "motions" / "cmu-salsa" / "61_05.bvh.gz"
    shutil.copy(src, salsa / "dancing_salsa.bvh.gz")
    save_motion(proc / "dancing_proc.npz", generate_motion("dancing", 3, n_frames=60))
    kw = dict(scene=str(env / "tinyresort.yaml"), size=(320, 180), protocol_options={"resort": {"intents": 1, "seconds": 0.4}})
    kp = {}
    for folder in (salsa, proc):
        run_place(_cfg(env, motions=str(folder), **kw), env / f"run_{folder.name}", show_progress=False, protocol=protocols.for_scene)
        m = json.loads((env / f"run_{folder.name}" / "manifest.json").read_text())
        assert [c["intent"] for c in m["clips"]] == ["dancing"]
        gt = _gt(env / f"run_{folder.name}")
        assert {a["intent"] for a in gt["annotations"]} == {"dancing"} and len(gt["annotations"]) == 12
        kp[folder.name] = np.array([np.reshape(a["keypoints"], (17, 3)) for a in
                                    sorted(gt["annotations"], key=lambda a: a["image_id"])])
    # same seed, same path: only the motion differs, so the keypoints do
    assert np.abs(kp["resort_salsa"][:, :, :2] - kp["resort_proc"][:, :, :2]).max() > 1.0
    with pytest.raises(RangebenchError, match=r"resort.intents.*holds 1 intent \(dancing\), 2 clips"):
        run_place(_cfg(env, motions=str(salsa), **{**kw, "protocol_options": {"resort": {"intents": 2, "seconds": 0.4}}}),
                  env / "run_two",
                  show_progress=False, protocol=protocols.for_scene)


def test_resort_subject_intents_pool():
    from rangebench.errors import RangebenchError
    from rangebench.place import PlaceConfig
    from rangebench.protocols.resort import subject_intents
    from rangebench.types import INTENTS

    rng = lambda: np.random.default_rng([0, 0x5245534F])  # noqa: E731
    from rangebench.protocols.resort import Resort

    def cfg(n, **kw):
        return PlaceConfig(protocol_options={"resort": {"intents": n}}, **kw)

    ten = subject_intents(cfg(10), rng())
    assert sorted(ten) == sorted(INTENTS)
    assert subject_intents(cfg(3), rng()) == ten[:3]  # the same seeded order
    eleven = subject_intents(cfg(11, with_none=True), rng())
    assert sorted(eleven) == sorted(INTENTS + ("none",))
    with pytest.raises(RangebenchError, match="resort.intents: expected 1..10, got 11"):
        Resort().options(cfg(11))
    with pytest.raises(RangebenchError, match="resort.intents: expected at least 1 clip, got 0"):
        Resort().options(cfg(0))
    with pytest.raises(RangebenchError, match=r"resort.minutes: not an option of protocol 'resort' \(its options: "
                                              r"intents, seconds\)"):
        Resort().options(PlaceConfig(protocol_options={"resort": {"minutes": 1}}))
    with pytest.raises(RangebenchError, match=r"protocol_options: no protocol 'robot' \(known: park, resort\)"):
        PlaceConfig(protocol_options={"robot": {}})


def test_none_share_deals_that_share_of_none_and_checks_its_value():
    from rangebench.errors import RangebenchError
    from rangebench.place import PlaceConfig
    from rangebench.place.motion_source import dealt_intents
    from rangebench.place.plan import IntentDealer

    assert dealt_intents(PlaceConfig()) == dealt_intents(PlaceConfig(with_none=False)) and "none" not in dealt_intents(PlaceConfig())
    assert dealt_intents(PlaceConfig(with_none=True)).count("none") == 1  # one in 11, as before
    half = PlaceConfig(none_share=0.5)
    assert half.with_none and dealt_intents(half).count("none") == 10 and len(dealt_intents(half)) == 20
    dealer = IntentDealer(np.random.default_rng(3), dealt_intents(PlaceConfig(none_share=0.25)))
    drawn = [dealer.next() for _ in range(13 * 4)]  # 4 rounds of 10 signals + 3 none
    assert drawn.count("none") == 12 and len(set(drawn) - {"none"}) == 10
    assert PlaceConfig(seed=4).fingerprint() == PlaceConfig(seed=4, none_share=None).fingerprint()
    assert PlaceConfig(none_share=0.5).fingerprint() != PlaceConfig(with_none=True).fingerprint()
    with pytest.raises(RangebenchError, match="none_share.*between 0 and 1"):
        PlaceConfig(none_share=1.0)
