"""Shared test builders (moved out of the test modules, so no test imports another)."""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from rangebench.bodies.motions import generate_motion, ground_motion
from rangebench.bodies.skeleton import JOINT_NAMES, PARENTS, forward_kinematics, rotvec_to_matrix, skeleton
from rangebench.types import Motion

CMU_NAMES = {
    "pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "spine1": "LowerBack",
    "left_knee": "LeftLeg", "right_knee": "RightLeg", "spine2": "Spine", "left_ankle": "LeftFoot",
    "right_ankle": "RightFoot", "spine3": "Spine1", "left_foot": "LeftToeBase", "right_foot": "RightToeBase",
    "neck": "Neck", "left_collar": "LeftShoulder", "right_collar": "RightShoulder", "head": "Head",
    "left_shoulder": "LeftArm", "right_shoulder": "RightArm", "left_elbow": "LeftForeArm",
    "right_elbow": "RightForeArm", "left_wrist": "LeftHand", "right_wrist": "RightHand",
}


DAZ_NAMES = {**{k: v for k, v in CMU_NAMES.items()}, "pelvis": "hip", "left_hip": "lThigh", "right_hip": "rThigh",
             "left_knee": "lShin", "right_knee": "rShin", "left_ankle": "lFoot", "right_ankle": "rFoot",
             "left_foot": "lToe", "right_foot": "rToe", "spine1": "abdomen", "spine2": "abdomen2", "spine3": "chest",
             "neck": "neck", "head": "head", "left_collar": "lCollar", "right_collar": "rCollar",
             "left_shoulder": "lShldr", "right_shoulder": "rShldr", "left_elbow": "lForeArm",
             "right_elbow": "rForeArm", "left_wrist": "lHand", "right_wrist": "rHand"}


MIXAMO_NAMES = {k: f"mixamorig:{v}" for k, v in CMU_NAMES.items()}


def write_bvh(path: Path, motion: Motion, names: dict, *, unit_m: float = 0.01, A=np.eye(3), fps: float = 60.0,
              tpose_frames: int = 0) -> np.ndarray:
    """A BVH of ``motion`` on the neutral SMPL-X skeleton (file axes ``A @ smplx``,
    ``unit_m`` metres per unit, ``tpose_frames`` rest frames first, Euler ZXY). Returns
    the SMPL-X-frame joint positions (T, 22, 3) m of the motion frames."""
    skel = skeleton(None)
    off = skel.offsets_m @ A.T / unit_m
    children = {j: [c for c in range(22) if PARENTS[c] == j] for j in range(22)}
    lines = ["HIERARCHY"]
    order = []  # channel data follow the hierarchy's depth-first order

    def emit(j, depth):
        order.append(j)
        ind = "  " * depth
        lines.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {names[JOINT_NAMES[j]]}")
        lines.append(ind + "{")
        lines.append(f"{ind}  OFFSET {off[j][0]:.6f} {off[j][1]:.6f} {off[j][2]:.6f}")
        ch = "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" if j == 0 else \
            "3 Zrotation Xrotation Yrotation"
        lines.append(f"{ind}  CHANNELS {ch}")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            lines.extend([f"{ind}  End Site", ind + "  {", f"{ind}    OFFSET 0.0 {0.05 / unit_m:.4f} 0.0", ind + "  }"])
        lines.append(ind + "}")

    emit(0, 0)
    go, bp = motion.global_orient, motion.body_pose
    R = rotvec_to_matrix(np.concatenate([go[:, None], bp], axis=1))  # (T, 22, 3, 3)
    R = A @ R @ A.T
    root = (motion.transl + skel.joints_m[0]) @ A.T / unit_m
    eul = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_euler("ZXY", degrees=True).reshape(len(go), 22, 3)
    rows = [np.concatenate([root[t], eul[t, order].ravel()]) for t in range(len(go))]
    rest_row = np.concatenate([root[0], np.zeros(66)])
    rows = [rest_row] * tpose_frames + rows
    lines += ["MOTION", f"Frames: {len(rows)}", f"Frame Time: {1.0 / fps:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in r) for r in rows]
    text = "\n".join(lines) + "\n"
    if path.name.endswith(".gz"):
        path.write_bytes(gzip.compress(text.encode()))
    else:
        path.write_text(text)
    return forward_kinematics(go, bp, motion.transl, skel)


def neutral_motion(intent: str, seed: int, n: int, fps: float = 60.0) -> Motion:
    m = generate_motion(intent, seed, n_frames=n, fps=fps)
    tr = ground_motion(m.global_orient, m.body_pose, m.transl, np.zeros(10))
    return Motion(m.global_orient, m.body_pose, tr, np.zeros(10), fps, m.intent, m.name)


SIDES = (("left", "L", "l", "Left"), ("right", "R", "r", "Right"))


def _sided(pattern: dict[str, str]) -> dict[str, str]:
    """SMPL-X joint -> BVH name from a pattern with {S}/{s}/{Side} for L/l/Left (R/r/Right)."""
    out = {}
    for smplx in JOINT_NAMES:
        side = next((s for s in SIDES if smplx.startswith(s[0] + "_")), None)
        key = smplx.split("_", 1)[1] if side else smplx
        pat = pattern[key]
        out[smplx] = pat.format(S=side[1], s=side[2], Side=side[3]) if side else pat
    return out


# the issue's skeleton: _L/_R suffixes, Shoulder_* the clavicle, a joint_Root above the hips
ISSUE = _sided({"pelvis": "Hips", "spine1": "Spine", "spine2": "Chest", "spine3": "UpperChest", "neck": "Neck",
                "head": "Head", "collar": "Shoulder_{S}", "shoulder": "UpperArm_{S}", "elbow": "LowerArm_{S}",
                "wrist": "Hand_{S}", "hip": "UpperLeg_{S}", "knee": "LowerLeg_{S}", "ankle": "Foot_{S}",
                "foot": "Toes_{S}"})


def write_skeleton_bvh(path: Path, motion: Motion, names: dict[str, str], *, unit_m: float = 0.01,
                       root: str | None = None, extras: tuple[tuple[str, str, tuple], ...] = (),
                       arm_offset_turn_deg: float = 0.0, zero_offsets: bool = False) -> np.ndarray:
    """A BVH of ``motion`` on the neutral SMPL-X skeleton with 6 channels on EVERY joint (the
    position channels carry each joint's true local position, per Blender: they replace the
    OFFSET). ``root``: an extra root joint at the origin above the hips; ``extras``:
    (name, parent SMPL-X joint, offset m) decoy joints with no motion; ``arm_offset_turn_deg``
    turns the elbows' and wrists' written OFFSETs about the vertical (the channels stay
    true: a reader that adds channels to offsets gets the arms wrong); ``zero_offsets``: every
    joint's OFFSET written as 0 0 0 (the channels alone carry the skeleton). Returns the true
    SMPL-X-frame joint positions (T, 22, 3) m."""
    skel = skeleton(None)
    off = skel.offsets_m / unit_m
    turn = Rotation.from_euler("y", arm_offset_turn_deg, degrees=True).as_matrix()
    T = motion.n_frames
    Rl = rotvec_to_matrix(np.concatenate([motion.global_orient[:, None], motion.body_pose], axis=1))
    eul = Rotation.from_matrix(Rl.reshape(-1, 3, 3)).as_euler("ZXY", degrees=True).reshape(T, 22, 3)
    pelvis_t = (motion.transl + skel.joints_m[0]) / unit_m
    kids = {j: [c for c in range(22) if PARENTS[c] == j] for j in range(22)}
    lines, cols = ["HIERARCHY"], []
    chans = "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"

    def node(kind, name, offset, depth, body, data):
        ind = "  " * depth
        lines.extend([f"{ind}{kind} {name}", ind + "{", f"{ind}  OFFSET {' '.join(f'{v:.6f}' for v in offset)}",
                      f"{ind}  {chans}"])
        cols.append(data)
        body(depth + 1)
        lines.append(ind + "}")

    def end_site(depth):
        ind = "  " * depth
        lines.extend([f"{ind}End Site", ind + "{", f"{ind}  OFFSET 0.0 {0.05 / unit_m:.4f} 0.0", ind + "}"])

    def emit(j, depth, kind):
        local = pelvis_t if j == 0 else np.broadcast_to(off[j], (T, 3))
        written = off[j] @ turn.T if JOINT_NAMES[j].endswith(("elbow", "wrist")) else off[j]
        written = np.zeros(3) if zero_offsets else written

        def body(d):
            for c in kids[j]:
                emit(c, d, "JOINT")
            for name, parent, o in extras:
                if parent == JOINT_NAMES[j]:
                    node("JOINT", name, np.asarray(o) / unit_m, d, end_site, np.zeros((T, 6)))
            if not kids[j]:
                end_site(d)
        node(kind, names[JOINT_NAMES[j]], written, depth, body, np.concatenate([local, eul[:, j]], axis=1))

    if root is None:
        emit(0, 0, "ROOT")
    else:
        node("ROOT", root, np.zeros(3), 0, lambda d: emit(0, d, "JOINT"), np.zeros((T, 6)))
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / motion.fps:.8f}"]
    data = np.concatenate(cols, axis=1)
    lines += [" ".join(f"{v:.6f}" for v in row) for row in data]
    path.write_text("\n".join(lines) + "\n")
    return forward_kinematics(motion.global_orient, motion.body_pose, motion.transl, skel)

