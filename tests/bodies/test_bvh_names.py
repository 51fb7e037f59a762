"""Any humanoid BVH in: joints found by name tokens with the hierarchy checked, position
channels replacing OFFSETs (as Blender reads them), a joint map for the rest, and one
error line naming what is left unmapped. Synthetic skeletons in each naming style."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rangebench.bodies.bvh import bvh_positions, import_bvh, map_joints, read_bvh, read_joint_map
from rangebench.bodies.bvh_joints import classify, tokens_of
from rangebench.bodies.keypoints import coco_keypoints_3d
from rangebench.bodies.skeleton import J, forward_kinematics, skeleton
from rangebench.errors import RangebenchError
from tests.helpers.bvh import (
    CMU_NAMES,
    DAZ_NAMES,
    ISSUE,
    MIXAMO_NAMES,
    _sided,
    neutral_motion,
    write_skeleton_bvh,
)

STYLES = {
    "issue": ISSUE,
    "cmu": CMU_NAMES, "daz": DAZ_NAMES, "mixamo": MIXAMO_NAMES,
    "blender-rigify": _sided({"pelvis": "pelvis", "spine1": "spine", "spine2": "spine.001", "spine3": "chest",
                              "neck": "neck", "head": "head", "collar": "shoulder.{S}", "shoulder": "upper_arm.{S}",
                              "elbow": "forearm.{S}", "wrist": "hand.{S}", "hip": "thigh.{S}", "knee": "shin.{S}",
                              "ankle": "foot.{S}", "foot": "toe.{S}"}),
    "unreal": _sided({"pelvis": "pelvis", "spine1": "spine_01", "spine2": "spine_02", "spine3": "spine_03",
                      "neck": "neck_01", "head": "head", "collar": "clavicle_{s}", "shoulder": "upperarm_{s}",
                      "elbow": "lowerarm_{s}", "wrist": "hand_{s}", "hip": "thigh_{s}", "knee": "calf_{s}",
                      "ankle": "foot_{s}", "foot": "ball_{s}"}),
    "biped": _sided({"pelvis": "Bip01 Pelvis", "spine1": "Bip01 Spine", "spine2": "Bip01 Spine1",
                     "spine3": "Bip01 Spine2", "neck": "Bip01 Neck", "head": "Bip01 Head",
                     "collar": "Bip01 {S} Clavicle", "shoulder": "Bip01 {S} UpperArm", "elbow": "Bip01 {S} Forearm",
                     "wrist": "Bip01 {S} Hand", "hip": "Bip01 {S} Thigh", "knee": "Bip01 {S} Calf",
                     "ankle": "Bip01 {S} Foot", "foot": "Bip01 {S} Toe0"}),
    "cmu-asf": _sided({"pelvis": "root", "spine1": "lowerback", "spine2": "upperback", "spine3": "thorax",
                       "neck": "lowerneck", "head": "head", "collar": "{s}clavicle", "shoulder": "{s}humerus",
                       "elbow": "{s}radius", "wrist": "{s}wrist", "hip": "{s}femur", "knee": "{s}tibia",
                       "ankle": "{s}foot", "foot": "{s}toes"}),
    "kinect": _sided({"pelvis": "SpineBase", "spine1": "SpineMid", "spine2": "SpineUpper", "spine3": "SpineShoulder",
                      "neck": "Neck", "head": "Head", "collar": "Clavicle{Side}", "shoulder": "Shoulder{Side}",
                      "elbow": "Elbow{Side}", "wrist": "Wrist{Side}", "hip": "Hip{Side}", "knee": "Knee{Side}",
                      "ankle": "Ankle{Side}", "foot": "Foot{Side}"}),
    "prefix-l_": _sided({"pelvis": "pelvis", "spine1": "spine_a", "spine2": "spine_b", "spine3": "spine_c",
                         "neck": "neck", "head": "head", "collar": "{s}_collar", "shoulder": "{s}_shoulder",
                         "elbow": "{s}_elbow", "wrist": "{s}_wrist", "hip": "{s}_hip", "knee": "{s}_knee",
                         "ankle": "{s}_ankle", "foot": "{s}_toe"}),
}


ISSUE_TINY = """HIERARCHY
ROOT joint_Root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Hips
  {
    OFFSET 0 90 0
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT UpperLeg_L
    {
      OFFSET 10 0 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
      JOINT LowerLeg_L
      {
        OFFSET 0 -40 0
        CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
        JOINT Foot_L
        {
          OFFSET 0 -40 0
          CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
          End Site
          {
            OFFSET 0 0 8
          }
        }
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.033333
0 0 0 0 0 0  0 90 0 0 0 0  10 0 0 0 0 0  0 -40 0 0 0 0  0 -40 0 0 0 0
5 0 0 0 0 0  1 95 2 0 0 90  12 -2 0 0 0 0  0 -45 0 0 90 0  0 -42 0 0 0 0
"""


def test_position_channels_replace_offsets_as_blender_reads_them(tmp_path):
    """Hand-computed forward kinematics of a 6-channels-on-every-bone clip (the issue's
    naming): each position channel is the joint's local position, not added to OFFSET."""
    p = tmp_path / "issue.bvh"
    p.write_text(ISSUE_TINY)
    pos = bvh_positions(read_bvh(p))
    # frame 0: the channels equal the offsets -> the rest skeleton
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [0, 90, 0], [10, 90, 0], [10, 50, 0], [10, 10, 0], [10, 10, 8]],
                               atol=1e-9)
    # frame 1: root at x 5; hips at (5,0,0) + (1,95,2), turned 90 deg about y (x -> -z, z -> x);
    # thigh local (12,-2,0) -> (0,-2,-12); knee local (0,-45,0) unturned by y; the knee's
    # 90 deg about x sends the ankle's local (0,-42,0) to (0,0,-42), then y: (-42,0,0);
    # the toe end site (0,0,8): x 90 -> (0,-8,0), y 90 -> (0,-8,0)
    hips = np.array([6.0, 95, 2])
    thigh = hips + [0, -2, -12]
    knee = thigh + [0, -45, 0]
    ankle = knee + [-42, 0, 0]
    np.testing.assert_allclose(pos[1], [[5, 0, 0], hips, thigh, knee, ankle, ankle + [0, -8, 0]], atol=1e-9)


@pytest.mark.parametrize("style", sorted(STYLES))
def test_every_naming_style_maps_every_joint(tmp_path, style):
    names = STYLES[style]
    m = neutral_motion("come to me", 1, 4, fps=30.0)
    write_skeleton_bvh(tmp_path / "s.bvh", m, names, root="joint_Root" if style == "issue" else None)
    clip = read_bvh(tmp_path / "s.bvh")
    got = {k: clip.names[j] for k, j in map_joints(clip).items()}
    want = {k: names[k] for k in ("pelvis", "neck", "head") + tuple(
        f"{s}_{b}" for s in ("left", "right")
        for b in ("hip", "knee", "ankle", "foot", "collar", "shoulder", "elbow", "wrist"))}
    assert got == want


def test_name_tokens_and_sides():
    assert tokens_of("mixamorig:LeftUpLeg") == ["left", "up", "leg"]
    assert tokens_of("Bip01 L Forearm") == ["bip", "01", "l", "forearm"]
    assert tokens_of("LHipJoint") == ["l", "hip", "joint"]
    cases = {"lShldr": ("left", "upperarm"), "Shoulder_L": ("left", "upperarm"), "LeftArm": ("left", "upperarm"),
             "UpperArm_R": ("right", "upperarm"), "r_forearm": ("right", "forearm"), "lfemur": ("left", "thigh"),
             "RightUpLeg": ("right", "thigh"), "LeftLeg": ("left", "shin"), "Knee_R": ("right", "shin"),
             "RIGHTHAND": ("right", "hand"), "hip": (None, "pelvis"), "Hips": (None, "pelvis"),
             "LeftHandIndex1": (None, None), "upperarm_twist_01_l": (None, None), "LeftToe_End": (None, None),
             "lowerback": (None, None), "Toes_L": ("left", "toe"), "ShoulderLeft": ("left", "upperarm")}
    assert {n: classify(n) for n in cases} == cases


def test_the_hierarchy_decides_shoulders_and_overrules_stray_names(tmp_path):
    """A ``LeftHand`` prop on the chest and a ``RightLegStrap`` on the pelvis sit shallower
    than the real joints: the wrist must be below the elbow, the knee below the thigh and
    above an ankle. A twist bone is no elbow."""
    m = neutral_motion("come to me", 1, 4, fps=30.0)
    extras = (("LeftHand", "spine3", (0.1, 0.0, 0.1)), ("RightLegStrap", "pelvis", (-0.1, 0.0, 0.1)),
              ("LeftForeArmTwist", "left_elbow", (0.1, 0.0, 0.0)))
    write_skeleton_bvh(tmp_path / "s.bvh", m, {**CMU_NAMES, "left_wrist": "LeftHand.001"}, extras=extras)
    clip = read_bvh(tmp_path / "s.bvh")
    got = {k: clip.names[j] for k, j in map_joints(clip).items()}
    assert got["left_wrist"] == "LeftHand.001" and got["right_knee"] == "RightLeg"
    assert got["left_elbow"] == "LeftForeArm"
    assert got["left_collar"] == "LeftShoulder" and got["left_shoulder"] == "LeftArm"


def test_issue_skeleton_imports_with_the_source_pose(tmp_path):
    """The issue's skeleton (joint_Root, _L/_R suffixes, 6 channels on every bone) with
    OFFSETs that disagree with the position channels (the arms' turned 90 deg): the
    imported body follows the channels, as Blender would show it."""
    m = neutral_motion("come to me", 3, 60, fps=30.0)
    truth = write_skeleton_bvh(tmp_path / "issue.bvh", m, ISSUE, root="joint_Root", arm_offset_turn_deg=90.0)
    got, rep = import_bvh(tmp_path / "issue.bvh", fps=30.0, skip_tpose=False)
    assert rep["units"] == "cm" and rep["up_axis"] == "+y" and rep["joints"]["left_collar"] == "Shoulder_L"
    j = forward_kinematics(got.global_orient, got.body_pose, got.transl, skeleton(None))
    err = np.linalg.norm(j + (truth[0, 0] - j[0, 0]) - truth, axis=-1)
    arms = [J[n] for n in ("left_elbow", "right_elbow", "left_wrist", "right_wrist")]
    assert err[:, arms].max() < 0.03 and err.mean() < 0.01, err.max(axis=0)
    kp = coco_keypoints_3d(got)
    assert np.ptp(kp[:, 9:11, 2]) > 0.1  # the waving arms move


def test_a_motion_folder_s_joint_map_names_its_bvh_joints(tmp_path):
    """``place --motions DIR``: a ``joint_map.json`` in the folder does for its BVH files what
    ``avatars import --joint-map`` does for one."""
    from rangebench.bodies.library import load_library

    m = neutral_motion("come to me", 2, 30, fps=30.0)
    write_skeleton_bvh(tmp_path / "come_to_me_1.bvh", m, {**ISSUE, "left_elbow": "Bone_07", "left_wrist": "Bone_08"})
    with pytest.raises(RangebenchError, match="left_elbow"):
        load_library(tmp_path)
    (tmp_path / "joint_map.json").write_text(json.dumps({"left_shoulder": "UpperArm_L", "left_elbow": "Bone_07",
                                                         "left_wrist": "Bone_08"}))
    lib = load_library(tmp_path)
    assert lib.intents == ("come to me",) and lib.pick("come to me", 0)[0] == "come_to_me_1.bvh"
    (tmp_path / "joint_map.json").write_text("{")
    with pytest.raises(RangebenchError, match="joint_map.json"):
        load_library(tmp_path)


def test_all_zero_offsets_take_the_skeleton_from_the_position_channels(tmp_path):
    """6 channels on every bone and every OFFSET 0 0 0: the rest skeleton (units, up axis)
    comes from the first frame's local positions, and the body follows the channels."""
    m = neutral_motion("go away", 1, 40, fps=30.0)
    truth = write_skeleton_bvh(tmp_path / "z.bvh", m, ISSUE, zero_offsets=True)
    assert "OFFSET 0.000000 0.000000 0.000000" in (tmp_path / "z.bvh").read_text()
    got, rep = import_bvh(tmp_path / "z.bvh", fps=30.0, skip_tpose=False)
    assert rep["units"] == "cm" and rep["up_axis"] == "+y"
    j = forward_kinematics(got.global_orient, got.body_pose, got.transl, skeleton(None))
    err = np.linalg.norm(j + (truth[0, 0] - j[0, 0]) - truth, axis=-1)
    assert err.mean() < 0.01, err.max(axis=0)


def test_unmapped_joints_name_themselves_and_a_joint_map_fixes_them(tmp_path):
    m = neutral_motion("come to me", 2, 30, fps=30.0)
    names = {**ISSUE, "left_elbow": "Bone_07", "left_wrist": "Bone_08"}
    write_skeleton_bvh(tmp_path / "odd.bvh", m, names)
    with pytest.raises(RangebenchError) as e:
        import_bvh(tmp_path / "odd.bvh")
    msg = str(e.value)
    assert "\n" not in msg and str(tmp_path / "odd.bvh") in msg
    # the shoulder is not found either: no elbow below it to tell it from the clavicle
    assert "no joint found for left_shoulder (candidates: Shoulder_L, UpperArm_L, Shoulder_R, UpperArm_R)" in msg
    assert "left_elbow (candidates: LowerArm_R)" in msg and "left_wrist (candidates: Hand_R)" in msg
    assert "Bone_07" in msg and "--joint-map" in msg and "right_elbow" not in msg.split("; joints")[0]
    jm = tmp_path / "map.json"
    jm.write_text(json.dumps({"left_shoulder": "UpperArm_L", "left_elbow": "Bone_07", "left_wrist": "Bone_08"}))
    got, rep = import_bvh(tmp_path / "odd.bvh", fps=30.0, joint_map=read_joint_map(jm), skip_tpose=False)
    assert rep["joints"]["left_elbow"] == "Bone_07" and got.n_frames == 30
    ok, _ = import_bvh(tmp_path / "odd.bvh", fps=30.0, skip_tpose=False,
                       joint_map={"left_shoulder": "UpperArm_L", "left_elbow": "Bone_07", "left_wrist": "Bone_08"})
    np.testing.assert_allclose(ok.body_pose, got.body_pose)
    for bad, match in (({"left_elbow": "Nope"}, "left_elbow -> 'Nope': no such joint in the file"),):
        with pytest.raises(RangebenchError, match=match):
            import_bvh(tmp_path / "odd.bvh", joint_map=bad)
    for text, match in (('{"left_pinky": "Bone_07"}', "left_pinky: not a joint the import drives"),
                        ('["Bone_07"]', "expected an object"), ("{", "not a JSON joint map"),
                        ('{"left_elbow": 3}', "left_elbow: expected a BVH joint name")):
        jm.write_text(text)
        with pytest.raises(RangebenchError, match=match):
            read_joint_map(jm)


def test_a_skeleton_without_a_neck_bone_takes_the_heads_parent(tmp_path):
    m = neutral_motion("come to me", 1, 4, fps=30.0)
    write_skeleton_bvh(tmp_path / "s.bvh", m, {**ISSUE, "neck": "UpperChest2"})
    clip = read_bvh(tmp_path / "s.bvh")
    got = {k: clip.names[j] for k, j in map_joints(clip).items()}
    assert got["neck"] == "UpperChest2" and got["head"] == "Head" and got["pelvis"] == "Hips"


def test_cli_imports_with_a_joint_map(tmp_path):
    from rangebench.bodies.motions import load_motion
    from tests.helpers.cli import run_cli

    write_skeleton_bvh(tmp_path / "odd.bvh", neutral_motion("dancing", 1, 20, fps=30.0),
                       {**ISSUE, "left_elbow": "Bone_07", "left_wrist": "Bone_08"})
    (tmp_path / "map.json").write_text(json.dumps({"left_shoulder": "UpperArm_L", "left_elbow": "Bone_07",
                                                   "left_wrist": "Bone_08"}))
    r = run_cli("avatars", "import", tmp_path / "odd.bvh", "--out", tmp_path / "odd.npz", "--joint-map",
                tmp_path / "map.json", "--intent", "dancing", "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["joints"]["left_elbow"] == "Bone_07" and rep["joints"]["left_collar"] == "Shoulder_L"
    assert load_motion(tmp_path / "odd.npz").n_frames == 20
