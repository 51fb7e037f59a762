"""BVH import: parser, forward kinematics, units/up axis, T-pose skip, resampling,
retargeting onto the SMPL-X skeleton, motion folders; the CMU salsa clips as real data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rangebench.bodies.bvh import bvh_positions, import_bvh, map_joints, read_bvh
from rangebench.bodies.keypoints import coco_keypoints_3d
from rangebench.bodies.library import fit_frames, intent_from_name, load_library
from rangebench.bodies.skeleton import J, forward_kinematics, skeleton
from rangebench.errors import RangebenchError
from rangebench.types import Motion
from tests.helpers.bvh import CMU_NAMES, DAZ_NAMES, MIXAMO_NAMES, neutral_motion, write_bvh

SALSA = Path(__file__).resolve().parents[2] / "avatars" / "motions" / "cmu-salsa"

# SMPL-X (x left, y up, z forward) -> a z-up file (x right, y forward... any proper rotation)
Z_UP = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])


def test_fk_of_a_tiny_bvh_gives_known_positions(tmp_path):
    p = tmp_path / "tiny.bvh"
    p.write_text("""HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT Arm
  {
    OFFSET 10 0 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {
      OFFSET 0 5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
1 2 3 0 0 0 0 0 0
1 2 3 90 0 0 0 0 90
""")
    clip = read_bvh(p)
    assert clip.names == ("Hips", "Arm", "Arm_end") and clip.parents == (-1, 0, 1) and clip.fps == 2.0
    pos = bvh_positions(clip)
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [11, 2, 3], [11, 7, 3]], atol=1e-9)
    # frame 1: root turned 90 deg about y (x -> -z, z -> x); the arm 90 deg about its x
    # (its +y end site -> +z locally, -> +x in the world)
    np.testing.assert_allclose(pos[1], [[1, 2, 3], [1, 2, -7], [6, 2, -7]], atol=1e-9)


@pytest.mark.parametrize("names,unit_m,A,unit_name,up", [
    (CMU_NAMES, 0.01, np.eye(3), "cm", "+y"),
    (DAZ_NAMES, 1.0, Z_UP, "m", "+z"),
    (MIXAMO_NAMES, 0.0254 / 0.45, np.eye(3), "cmu", "+y"),
])
def test_round_trip_recovers_joint_positions(tmp_path, names, unit_m, A, unit_name, up):
    m = neutral_motion("come to me", 3, 120)
    path = tmp_path / "clip.bvh.gz"
    truth = write_bvh(path, m, names, unit_m=unit_m, A=A, fps=60.0, tpose_frames=12)
    got, rep = import_bvh(path, intent="come to me", fps=30.0)
    assert rep["units"] == unit_name and rep["up_axis"] == up
    assert rep["skipped_tpose_frames"] == 12 and rep["source_fps"] == pytest.approx(60.0)
    assert got.fps == 30.0 and got.n_frames == 60 and got.intent == "come to me"
    j = forward_kinematics(got.global_orient, got.body_pose, got.transl, skeleton(None))
    want = truth[::2]
    # the import re-centres the start over the origin and puts the lowest foot on the floor
    shift = want[0, 0] - j[0, 0]
    err = np.linalg.norm(j + shift - want, axis=-1)
    arms = [J[n] for n in ("left_elbow", "right_elbow", "left_wrist", "right_wrist")]
    legs = [J[n] for n in ("left_knee", "right_knee", "left_ankle", "right_ankle")]
    assert err[:, arms].max() < 0.03 and err[:, legs].max() < 0.01, err.max(axis=0)
    assert err.mean() < 0.01
    # the COCO ground truth follows the retargeted body: wrists where the source's are
    kp_got, kp_want = coco_keypoints_3d(got), coco_keypoints_3d(Motion(m.global_orient[::2], m.body_pose[::2],
                                                                       m.transl[::2], m.betas, 30.0))
    d = kp_got - kp_got[:, 11:13].mean(axis=1, keepdims=True) - (kp_want - kp_want[:, 11:13].mean(axis=1, keepdims=True))
    assert np.linalg.norm(d[:, 9:11], axis=-1).max() < 0.04
    assert np.linalg.norm(d[:, 0], axis=-1).max() < 0.03  # the nose: head orientation carried over


def _tilt_collar_bones(path: Path, deg: float) -> None:
    """Rewrite a written BVH so that both clavicles point ``deg`` up at rest (as CMU's do)."""
    lines = path.read_text().splitlines()
    for side, sign in (("LeftArm", 1.0), ("RightArm", -1.0)):
        i = next(k for k, line in enumerate(lines) if line.strip() == f"JOINT {side}") + 2
        ind, (x, y, z) = lines[i][:lines[i].index("OFFSET")], map(float, lines[i].split()[1:])
        a = np.radians(deg) * sign
        lines[i] = f"{ind}OFFSET {x * np.cos(a) - y * np.sin(a):.6f} {x * np.sin(a) + y * np.cos(a):.6f} {z:.6f}"
    path.write_text("\n".join(lines) + "\n")


def test_clavicles_take_their_swing_from_the_captures_own_rest_pose(tmp_path, monkeypatch):
    """A skeleton whose clavicles point 23 deg up at rest, standing still: the imported
    shoulders stay where SMPL-X's are (taking the absolute bone direction would raise them,
    and real DAZ clips' clavicles dropped them by ~7 cm)."""
    from rangebench.bodies import bvh

    m = neutral_motion("come to me", 3, 40)
    still = Motion(np.zeros_like(m.global_orient), np.zeros_like(m.body_pose), m.transl * 0, np.zeros(10), 60.0)
    path = tmp_path / "tilted.bvh"
    write_bvh(path, still, CMU_NAMES, unit_m=0.01, fps=60.0)
    _tilt_collar_bones(path, 23.0)

    def shoulder_height_above_hips(motion):
        kp = coco_keypoints_3d(motion)
        return float((kp[:, 5:7, 2].mean() - kp[:, 11:13, 2].mean()))

    want = shoulder_height_above_hips(still)
    got, _ = import_bvh(path, fps=30.0)
    assert shoulder_height_above_hips(got) == pytest.approx(want, abs=0.003)
    monkeypatch.setattr(bvh, "_DELTA_SWING", ())  # the absolute direction, for contrast
    raised, _ = import_bvh(path, fps=30.0)
    assert shoulder_height_above_hips(raised) > want + 0.02


def test_bad_bvh_files_name_file_and_problem(tmp_path):
    cases = {
        "no_hierarchy.bvh": "hello\n",
        "short_offset.bvh": "HIERARCHY\nROOT a\n{\nOFFSET 0 0\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n\n",
        "rows.bvh": "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n}\n"
                    "MOTION\nFrames: 2\nFrame Time: 0.1\n0 0 0\n",
    }
    msgs = {}
    for name, text in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(RangebenchError) as e:
            read_bvh(tmp_path / name)
        msgs[name] = str(e.value)
        assert str(tmp_path / name) in msgs[name]
    assert "OFFSET needs three numbers" in msgs["short_offset.bvh"]
    assert "expected 2 frames x 3 channels, got 1 rows" in msgs["rows.bvh"]
    # a skeleton without arms cannot drive a body
    (tmp_path / "legs.bvh").write_text("HIERARCHY\nROOT Hips\n{\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation "
                                       "Zrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0\n")
    with pytest.raises(RangebenchError, match="no joint found for left_hip"):
        import_bvh(tmp_path / "legs.bvh")


def test_motion_folder_intents_from_sidecar_and_names(tmp_path):
    m = neutral_motion("dancing", 1, 90, fps=30.0)
    write_bvh(tmp_path / "happy_to_see_you_take2.bvh", m, CMU_NAMES, fps=30.0)
    write_bvh(tmp_path / "clip7.bvh", m, CMU_NAMES, fps=30.0)
    (tmp_path / "intents.json").write_text(json.dumps({"clip7": "none"}))
    lib = load_library(tmp_path)
    assert lib.intents == ("happy to see you", "none")
    name, got = lib.pick("none", 5)
    assert name == "clip7.bvh" and got.intent == "none"
    assert intent_from_name("we-have-a-deal_01") == "we have a deal" and intent_from_name("goal") is None
    short = fit_frames(got, 120, 30.0)  # 90 frames loop to 120
    assert short.n_frames == 120 and np.allclose(short.body_pose[90], got.body_pose[0])
    (tmp_path / "mystery.bvh").write_text((tmp_path / "clip7.bvh").read_text())
    with pytest.raises(RangebenchError, match="mystery.bvh: no intent"):
        load_library(tmp_path)
    (tmp_path / "intents.json").write_text(json.dumps({"mystery.bvh": "juggling"}))
    with pytest.raises(RangebenchError, match="unknown intent 'juggling'"):
        load_library(tmp_path)


def test_salsa_clips_import_as_people(tmp_path):
    """Real data: the CMU salsa clips (DAZ skeleton, metres, y up, 120 fps)."""
    clip = read_bvh(SALSA / "61_05.bvh.gz")
    assert sum(1 for c in clip.channels if c) == 43 and clip.motion.shape[1] == 132 and clip.fps == pytest.approx(120.0, rel=1e-3)
    jm = map_joints(clip)
    assert clip.names[jm["left_shoulder"]] == "lShldr" and clip.names[jm["pelvis"]] == "hip"
    m, rep = import_bvh(SALSA / "61_05.bvh.gz", intent="dancing")
    assert rep["units"] == "m" and rep["up_axis"] == "+y"
    assert rep["source_frames"] == 1678 and rep["skipped_tpose_frames"] < 120
    # CMU clips open with one T-pose frame; 30 fps over the rest (frame time 0.008333 s)
    assert rep["skipped_tpose_frames"] == 1
    assert m.fps == 30.0 and m.n_frames == int((1678 - 2) * 0.008333 * 30) + 1 == 419
    kp = coco_keypoints_3d(m)
    standing = np.median(kp[:, 0, 2])  # nose height above the floor
    assert 1.45 < standing < 1.75
    # the feet touch the floor; a dancer moves around, within a few metres
    assert kp[:, 15:17, 2].min() == pytest.approx(0.08, abs=0.04)
    travel = np.ptp(kp[:, 11:13].mean(axis=1)[:, :2], axis=0)
    assert (travel > 0.2).all() and (travel < 4.0).all()
    # the arms move: the wrist height varies by more than 20 cm over the clip
    assert np.ptp(kp[:, 9:11, 2]) > 0.2


def test_place_drives_avatars_from_a_motion_folder(tmp_path):
    from rangebench.place import PlaceConfig
    from rangebench.place.motion_source import avatar_motion, placement_intents

    m = neutral_motion("surprise", 2, 150, fps=30.0)
    write_bvh(tmp_path / "surprise_a.bvh", m, CMU_NAMES, fps=30.0)
    write_bvh(tmp_path / "none_walk.bvh", neutral_motion("dancing", 3, 150, fps=30.0), DAZ_NAMES, fps=30.0)
    cfg = PlaceConfig(motions=str(tmp_path))
    assert placement_intents(cfg) == ("surprise", "none")
    a = avatar_motion(cfg, "surprise", 4, 60, 30.0)
    assert a.n_frames == 60 and a.intent == "surprise"
    assert np.allclose(a.body_pose, avatar_motion(cfg, "surprise", 4, 60, 30.0).body_pose)
    assert placement_intents(PlaceConfig(with_none=True))[-1] == "none" and len(placement_intents(PlaceConfig())) == 10
    # runs without a motion folder keep their config fingerprint
    assert "motions" not in PlaceConfig().to_dict() and PlaceConfig(motions=str(tmp_path)).fingerprint() != \
        PlaceConfig().fingerprint()
