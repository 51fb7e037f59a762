"""BVH motion capture in: parse, forward kinematics, retarget onto the SMPL-X skeleton.

``read_bvh`` parses any BVH (hierarchy, per-joint channel order, end sites) and
``bvh_positions`` gives world joint positions. ``import_bvh`` turns a clip into a
rangebench ``Motion`` (SMPL-X parameters on the shared skeleton), so every body backend
can play it and the COCO-17 ground truth follows the retargeted body:

- joints by name tokens with the hierarchy checked (``bvh_joints``): CMU/cgspeed
  (``Hips``, ``LeftUpLeg``, ``LeftArm``...), DAZ (``hip``, ``lThigh``, ``lShldr``...),
  Mixamo (``mixamorig:Hips``...), ``UpperArm_L``/``Shoulder.R``/``l_thigh`` styles, and a
  joint map for the rest;
- position channels on any joint are its local position, replacing its OFFSET (as
  Blender reads them), rotation channels compose in file order;
- units from the data: the rest skeleton's height is compared with a person's
  (metres, centimetres, millimetres, inches, or CMU's own 0.45-inch units);
- up axis from the data (the rest skeleton's feet-to-head direction), facing from the
  hips' left-right axis;
- a leading T-pose (arms straight out, as many captures start) is skipped;
- resampled to ``fps`` (positions linearly, rotations by slerp);
- retargeting matches bone directions: the pelvis and trunk take full rotations from
  hip and shoulder frames (the trunk's twist spread over the three spine joints),
  limbs swing onto the captured bone directions, clavicles and neck by the captured
  swing away from the capture's own rest direction (skeletons disagree on where those
  short bones point), the head takes the captured head orientation. Bone lengths are
  SMPL-X's, the root path is scaled by leg length.
"""

from __future__ import annotations

import gzip
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rangebench.bodies.bvh_joints import REQUIRED_JOINTS, missing_joints_message, read_joint_map
from rangebench.bodies.bvh_joints import map_joints as _map_joints
from rangebench.bodies.skeleton import PARENTS, J, forward_kinematics, matrix_to_rotvec, skeleton, sole_heights
from rangebench.errors import RangebenchError, file_error
from rangebench.types import Motion

__all__ = ["BvhClip", "read_bvh", "bvh_positions", "import_bvh", "map_joints", "read_joint_map", "UNIT_CANDIDATES_M"]

# metres per file unit; CMU's ASF/AMC units are 0.45 inch (the cgspeed BVH keep them)
UNIT_CANDIDATES_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45}
_PERSON_HEIGHT_M = 1.7

# bones whose direction drives a joint's swing: joint -> the child that defines it
_SWING = (("neck", "head"), ("left_collar", "left_shoulder"), ("right_collar", "right_shoulder"),
          ("left_shoulder", "left_elbow"), ("right_shoulder", "right_elbow"),
          ("left_elbow", "left_wrist"), ("right_elbow", "right_wrist"),
          ("left_hip", "left_knee"), ("right_hip", "right_knee"),
          ("left_knee", "left_ankle"), ("right_knee", "right_ankle"),
          ("left_ankle", "left_foot"), ("right_ankle", "right_foot"))


@dataclass(frozen=True)
class BvhClip:
    """A parsed BVH. ``names`` (n,) joints in file order (end sites as ``<parent>_end``),
    ``parents`` (n,) (-1 root), ``offsets`` (n, 3) file units, ``channels`` per joint
    (names such as ``Xposition``, ``Zrotation``), ``motion`` (T, total channels) values
    (degrees for rotations), ``frame_time_s``."""

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    motion: np.ndarray
    frame_time_s: float
    path: str = ""

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time_s


def _open_text(path: Path) -> str:
    raw = path.read_bytes()
    if raw[:2] == b"\x1f\x8b":
        raw = gzip.decompress(raw)
    return raw.decode("utf-8", errors="replace")


class _Hierarchy:
    """The HIERARCHY section being read: one method per keyword."""

    def __init__(self, path: Path):
        self.path = path
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[np.ndarray] = []
        self.channels: list[tuple[str, ...]] = []
        self.stack: list[int] = []
        self.pending: int | None = None

    def _add(self, name: str) -> None:
        self.names.append(name)
        self.parents.append(self.stack[-1] if self.stack else -1)
        self.offsets.append(np.zeros(3))
        self.channels.append(())
        self.pending = len(self.names) - 1

    def joint(self, tok, line):
        if len(tok) < 2:
            raise file_error(self.path, f"line {line}: {tok[0]} without a name")
        self._add(" ".join(tok[1:]))

    def end(self, tok, line):
        parent = self.stack[-1] if self.stack else -1
        self._add(f"{self.names[parent]}_end" if parent >= 0 else "end")

    def open(self, tok, line):
        if self.pending is None:
            raise file_error(self.path, f"line {line}: '{{' without a joint")
        self.stack.append(self.pending)
        self.pending = None

    def close(self, tok, line):
        if not self.stack:
            raise file_error(self.path, f"line {line}: unbalanced '}}'")
        self.stack.pop()

    def offset(self, tok, line):
        try:
            if len(tok) != 4:
                raise ValueError
            off = np.array([float(v) for v in tok[1:4]])
            if not (np.abs(off) <= MAX_POSITION_UNITS).all():
                raise file_error(self.path, f"line {line}: OFFSET {' '.join(tok[1:])}: beyond +-{MAX_POSITION_UNITS:g} "
                                            f"file units (no skeleton is that large)")
            self.offsets[self.stack[-1]] = off
        except (ValueError, IndexError):
            raise file_error(self.path, f"line {line}: OFFSET needs three numbers, got {' '.join(tok[1:])!r}") from None

    def chans(self, tok, line):
        try:
            n = int(tok[1])
        except (ValueError, IndexError):
            raise file_error(self.path, f"line {line}: CHANNELS needs a count") from None
        ch = tuple(tok[2:2 + n])
        ok = len(ch) == n and all(c[1:].lower() in ("position", "rotation") and c[0].upper() in "XYZ" for c in ch)
        if not ok or not self.stack:
            raise file_error(self.path, f"line {line}: bad CHANNELS {' '.join(tok[1:])!r}")
        self.channels[self.stack[-1]] = ch

    def read(self, lines: list[str]) -> int:
        """Parse up to MOTION; returns the index of the line after it."""
        handlers = {"ROOT": self.joint, "JOINT": self.joint, "END": self.end, "{": self.open, "}": self.close,
                    "OFFSET": self.offset, "CHANNELS": self.chans, "HIERARCHY": lambda tok, line: None}
        for i, ln in enumerate(lines):
            tok = ln.split()
            if not tok:
                continue
            key = tok[0].upper()
            if key == "MOTION":
                break
            if key not in handlers:
                raise file_error(self.path, f"line {i + 1}: unexpected {tok[0]!r} in HIERARCHY")
            handlers[key](tok, i + 1)
        else:
            i = len(lines)
        if not self.names:
            raise file_error(self.path, "no HIERARCHY (not a BVH file)")
        if self.stack:
            raise file_error(self.path, "HIERARCHY ends inside a joint (missing '}')")
        return i + 1


# beyond these a value is no capture (a rotation of 1e308 degrees, a hip 1e308 units away):
# refused rather than turned into a garbage pose (a real clip stays within a few turns and
# a few hundred metres, in any unit the importer knows)
MAX_ANGLE_DEG = 1e4
MAX_POSITION_UNITS = 1e5


def _motion_header(lines: list[str], i: int, path: Path) -> tuple[int, float, int]:
    """(frames the header says, frame time s, index of the first data line) of MOTION."""
    meta = {}
    while i < len(lines) and len(meta) < 2:
        m = re.match(r"\s*(Frames|Frame Time)\s*:\s*(\S+)", lines[i], re.I)
        i += 1
        if m:
            meta[m.group(1).lower()] = m.group(2)
    try:
        n_frames, frame_time = int(meta["frames"]), float(meta["frame time"])
    except (KeyError, ValueError):
        raise file_error(path, "MOTION needs 'Frames:' and 'Frame Time:'") from None
    if n_frames < 1 or not frame_time > 0:
        raise file_error(path, f"Frames must be >= 1 and Frame Time > 0, got {n_frames}, {frame_time}")
    return n_frames, frame_time, i


def _read_motion(lines: list[str], i: int, n_ch: int, path: Path) -> tuple[np.ndarray, float, list[int]]:
    """The MOTION section from line index ``i``: (frames (T, n_ch), frame time s, the line
    number of each frame). Every data row is read: a header whose ``Frames:`` disagrees
    with the rows that follow is refused with both numbers (importing only the header's
    count would drop the rest of the capture without a word)."""
    n_frames, frame_time, first = _motion_header(lines, i, path)
    numbers = [k + 1 for k in range(first, len(lines)) if lines[k].strip()]
    rows = [lines[k - 1] for k in numbers]
    if len(rows) > n_frames:
        raise file_error(path, f"MOTION: the header says 'Frames: {n_frames}' but {len(rows)} frame rows follow; "
                               f"correct the Frames line (to {len(rows)} to import them all) or cut the extra rows")
    try:
        data = np.array([[float(v) for v in ln.split()] for ln in rows], float)
    except ValueError:
        raise file_error(path, "MOTION: non-numeric value in the frame data") from None
    if data.ndim != 2 or data.shape != (n_frames, n_ch):
        got = data.shape if data.ndim == 2 else (len(data),)
        raise file_error(path, f"MOTION: expected {n_frames} frames x {n_ch} channels, got {got[0]} rows"
                               f"{f' x {got[1]}' if len(got) > 1 else ''}")
    return data, frame_time, numbers


def _check_values(data: np.ndarray, names: list[str], channels: list[tuple[str, ...]], line_numbers: list[int],
                  path: Path) -> None:
    """Refuse a non-finite or absurd frame value, naming its frame, line and channel."""
    labels = [(n, c) for n, chans in zip(names, channels) for c in chans]
    limit = np.array([MAX_POSITION_UNITS if c[1:].lower() == "position" else MAX_ANGLE_DEG for _, c in labels])
    bad = ~(np.abs(data) <= limit)  # NaN compares False: bad too
    if not bad.any():
        return
    t, k = (int(v) for v in np.argwhere(bad)[0])
    (joint, ch), v = labels[k], data[t, k]
    what = "a rotation in degrees" if ch[1:].lower() == "rotation" else "a position in file units"
    why = "not a finite number" if not np.isfinite(v) else f"beyond +-{limit[k]:g} for {what}"
    raise file_error(path, f"MOTION frame {t + 1} (line {line_numbers[t]}): {joint} {ch} = {v:g}: {why}"
                           f"{f' ({int(bad.sum())} such values)' if bad.sum() > 1 else ''}")


def read_bvh(path: str | Path) -> BvhClip:
    """Parse a BVH file (plain or gzip). Bad file -> ``RangebenchError`` naming it and the line."""
    path = Path(path)
    if not path.is_file():
        raise file_error(path, "BVH file not found")
    try:
        lines = _open_text(path).splitlines()
    except (OSError, EOFError, gzip.BadGzipFile) as e:
        raise file_error(path, f"not readable ({e})") from None
    h = _Hierarchy(path)
    i = h.read(lines)
    data, frame_time, numbers = _read_motion(lines, i, sum(len(c) for c in h.channels), path)
    _check_values(data, h.names, h.channels, numbers, path)
    return BvhClip(tuple(h.names), tuple(h.parents), np.asarray(h.offsets), tuple(h.channels), data, frame_time,
                   str(path))


def _axis_rot(axis: str, deg: np.ndarray) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i = "XYZ".index(axis.upper())
    j, k = (i + 1) % 3, (i + 2) % 3
    R[..., i, i] = 1.0
    R[..., j, j], R[..., j, k], R[..., k, j], R[..., k, k] = c, -s, s, c
    return R


def bvh_positions(clip: BvhClip, *, with_rotations: bool = False):
    """World positions (T, n, 3) of every joint and end site, file units and axes (and
    world rotations (T, n, 3, 3)). Rotation channels compose in file order (the first
    listed is outermost); position channels replace the joint's offset."""
    T, n = clip.n_frames, len(clip.names)
    pos = np.zeros((T, n, 3))
    Rw = np.zeros((T, n, 3, 3))
    col = 0
    for j in range(n):
        local_t = np.broadcast_to(clip.offsets[j], (T, 3)).copy()
        R = np.broadcast_to(np.eye(3), (T, 3, 3)).copy()
        for ch in clip.channels[j]:
            v = clip.motion[:, col]
            col += 1
            if ch[1:].lower() == "position":
                local_t[:, "XYZ".index(ch[0].upper())] = v
            else:
                R = R @ _axis_rot(ch[0], v)
        p = clip.parents[j]
        if p < 0:
            pos[:, j], Rw[:, j] = local_t, R
        else:
            pos[:, j] = pos[:, p] + np.einsum("tij,tj->ti", Rw[:, p], local_t)
            Rw[:, j] = Rw[:, p] @ R
    return (pos, Rw) if with_rotations else pos


def map_joints(clip: BvhClip, joint_map: dict[str, str] | None = None) -> dict[str, int]:
    """SMPL-X joint name -> BVH joint index for the joints found: by name tokens with the
    hierarchy checked (``bvh_joints``), ``joint_map`` (SMPL-X name -> BVH name) first."""
    return _map_joints(clip.names, clip.parents, joint_map, path=clip.path)


def _rest_positions(clip: BvhClip) -> np.ndarray:
    """Rest (all rotations zero) positions (n, 3), file units; the root at its offset. A
    non-root joint with position channels and an all-zero OFFSET (files that key every
    bone's translation) takes its first frame's local position as its rest offset, as
    its position channels replace the offset in every frame."""
    n = len(clip.names)
    pos = np.zeros((n, 3))
    first = _first_frame_translations(clip)
    for j in range(n):
        p = clip.parents[j]
        off = first[j] if p >= 0 and j in first and not np.any(clip.offsets[j]) else clip.offsets[j]
        pos[j] = off + (pos[p] if p >= 0 else 0.0)
    return pos


def _first_frame_translations(clip: BvhClip) -> dict[int, np.ndarray]:
    """Joint index -> its local position in the first frame, for joints with position
    channels (axes the channels leave out keep the OFFSET's value)."""
    out, col = {}, 0
    for j, chans in enumerate(clip.channels):
        t = np.array(clip.offsets[j], float)
        has = False
        for ch in chans:
            if ch[1:].lower() == "position" and clip.n_frames:
                t["XYZ".index(ch[0].upper())] = clip.motion[0, col]
                has = True
            col += 1
        if has:
            out[j] = t
    return out


def _frame(left: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Orthonormal (..., 3, 3) with columns (left, up, forward) from a left and an up vector."""
    u = up / np.linalg.norm(up, axis=-1, keepdims=True)
    l = left - (left * u).sum(-1, keepdims=True) * u
    l = l / np.maximum(np.linalg.norm(l, axis=-1, keepdims=True), 1e-12)
    f = np.cross(l, u)
    return np.stack([l, u, f], axis=-1)


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotations (T, 3, 3) taking unit vectors a (T, 3) onto b (T, 3)."""
    a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)
    b = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-12)
    v = np.cross(a, b)
    c = (a * b).sum(-1)
    s = np.linalg.norm(v, axis=-1)
    # opposite vectors: half a turn about any perpendicular axis
    perp = np.cross(a, np.where(np.abs(a[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    axis = np.where(s[:, None] > 1e-9, v / np.maximum(s, 1e-12)[:, None],
                    perp / np.linalg.norm(perp, axis=-1, keepdims=True))
    ang = np.arctan2(s, c)
    from rangebench.bodies.skeleton import rotvec_to_matrix

    return rotvec_to_matrix(axis * ang[:, None])


def units_of(clip: BvhClip, jmap: dict[str, int]) -> tuple[str, float]:
    """(unit name, metres per unit): the candidate unit that makes the rest skeleton's
    head-to-ankle height closest to a person's."""
    rest = _rest_positions(clip)
    ank = 0.5 * (rest[jmap["left_ankle"]] + rest[jmap["right_ankle"]])
    top = rest[jmap["head"]] if "head" in jmap else rest[jmap["neck"]]
    h = float(np.linalg.norm(top - ank))
    if not h > 0:
        raise file_error(clip.path, "the rest skeleton has no height (head and ankles coincide)")
    # the head joint sits ~0.2 m under the crown, the ankle ~0.08 m over the sole
    want = _PERSON_HEIGHT_M * 0.83
    name = min(UNIT_CANDIDATES_M, key=lambda k: abs(np.log(h * UNIT_CANDIDATES_M[k] / want)))
    return name, UNIT_CANDIDATES_M[name]


def _axes(clip: BvhClip, jmap: dict[str, int]) -> np.ndarray:
    """Rotation (3, 3) from BVH world axes to SMPL-X axes (x left, y up, z forward),
    from the rest skeleton: up = ankles -> neck, left = right hip -> left hip."""
    rest = _rest_positions(clip)
    up = rest[jmap["neck"]] - 0.5 * (rest[jmap["left_ankle"]] + rest[jmap["right_ankle"]])
    # snap to the nearest file axis: the file has one up axis
    k = int(np.argmax(np.abs(up)))
    up_axis = np.zeros(3)
    up_axis[k] = np.sign(up[k])
    left = rest[jmap["left_hip"]] - rest[jmap["right_hip"]]
    left = left - left @ up_axis * up_axis
    F = _frame(left, up_axis)  # columns: left, up, forward in file axes
    return F.T


def _is_tpose(world: dict[str, np.ndarray], up: np.ndarray) -> np.ndarray:
    """(T,) bool: both arms out to the side, shoulder -> wrist within 30 degrees of
    horizontal and the elbows nearly straight (bent < 35 degrees; SMPL-X's own rest
    pose has 23)."""
    out = np.ones(len(world["pelvis"]), bool)
    for side in ("left", "right"):
        whole = world[f"{side}_wrist"] - world[f"{side}_shoulder"]
        upper = world[f"{side}_elbow"] - world[f"{side}_shoulder"]
        fore = world[f"{side}_wrist"] - world[f"{side}_elbow"]
        unit = lambda v: v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)  # noqa: E731
        horiz = np.abs(unit(whole) @ up) < np.sin(np.radians(30))
        straight = (unit(upper) * unit(fore)).sum(-1) > np.cos(np.radians(35))
        out &= horiz & straight
    return out


def _resample(x: np.ndarray, t_src: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Linear interpolation along axis 0."""
    flat = x.reshape(len(x), -1)
    out = np.stack([np.interp(t_out, t_src, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape((len(t_out),) + x.shape[1:])


def _slerp(R: np.ndarray, t_src: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation, Slerp

    return Slerp(t_src, Rotation.from_matrix(R))(t_out).as_matrix()


def import_bvh(path: str | Path, *, intent: str | None = None, fps: float = 30.0, skip_tpose: bool = True,
               name: str | None = None, joint_map: dict[str, str] | None = None) -> tuple[Motion, dict]:
    """A BVH clip as a rangebench ``Motion`` on the neutral SMPL-X skeleton (see the module
    docstring), plus a report (``units``, ``metres_per_unit``, ``up_axis``, ``source_fps``,
    ``skipped_tpose_frames``, ``joints`` mapped). ``joint_map`` (SMPL-X/COCO joint name ->
    BVH joint name, see ``read_joint_map``) names joints the name tokens miss. Bad file ->
    ``RangebenchError`` naming it."""
    clip = read_bvh(path)
    if not fps > 0:
        raise RangebenchError(f"--fps: expected > 0, got {fps}")
    jmap = map_joints(clip, joint_map)
    missing = [k for k in REQUIRED_JOINTS if k not in jmap]
    if missing:
        raise file_error(path, missing_joints_message(clip.names, missing))
    unit, m_per_unit = units_of(clip, jmap)
    C = _axes(clip, jmap)
    pos, Rw = bvh_positions(clip, with_rotations=True)
    pos = pos @ C.T * m_per_unit
    world = {k: pos[:, j] for k, j in jmap.items()}
    up = np.array([0.0, 1.0, 0.0])
    T0 = clip.n_frames
    start = 0
    if skip_tpose:
        tp = _is_tpose(world, up)
        while start < T0 and tp[start]:
            start += 1
        if start == T0:
            start = 0  # all T-pose: keep it
    t_src = np.arange(start, T0) * clip.frame_time_s
    n_out = int(np.floor((t_src[-1] - t_src[0]) * fps + 1e-3)) + 1
    t_out = np.minimum(t_src[0] + np.arange(n_out) / fps, t_src[-1])
    world = {k: _resample(v[start:], t_src, t_out) for k, v in world.items()}
    head_R = None
    if "head" in jmap and len(t_src) > 1:
        head_R = _slerp(C @ Rw[start:, jmap["head"]] @ C.T, t_src, t_out)
    elif "head" in jmap:
        head_R = (C @ Rw[start:, jmap["head"]] @ C.T)[:1]
    rest = _rest_positions(clip) @ C.T
    go, bp, tr = _retarget(world, head_R, jmap, {k: rest[j] for k, j in jmap.items()})
    label = intent
    motion = Motion(go, bp, tr, np.zeros(10), fps, label, name or Path(path).name.split(".")[0])
    report = {"file": str(path), "units": unit, "metres_per_unit": m_per_unit,
              "up_axis": ("+" if C[1][int(np.argmax(np.abs(C[1])))] > 0 else "-") + "xyz"[int(np.argmax(np.abs(C[1])))],
              "source_fps": clip.fps, "source_frames": T0, "skipped_tpose_frames": start,
              "n_frames": motion.n_frames, "fps": fps, "joints": {k: clip.names[j] for k, j in jmap.items()}}
    return motion, report


# short bones whose rest direction is a skeleton's convention (a CMU clavicle points 23 deg
# up, a DAZ one down and back): they take the capture's swing away from its own rest
# direction, not its absolute direction (which would raise or drop SMPL-X's shoulders)
_DELTA_SWING = ("left_collar", "right_collar", "neck")


def _retarget(world: dict[str, np.ndarray], head_R: np.ndarray | None, jmap: dict[str, int],
              rest_cap: dict[str, np.ndarray] | None = None):
    """SMPL-X (global_orient (T, 3), body_pose (T, 21, 3), transl (T, 3)) whose bones point
    like the captured ones; ``world`` SMPL-X-axis joint positions (T, 3) in metres,
    ``rest_cap`` the capture's rest positions (3,) in the same axes (any unit)."""
    skel = skeleton(None)
    rest = skel.joints_m
    T = len(world["pelvis"])
    Rw = np.zeros((T, 22, 3, 3))
    Rw[:] = np.eye(3)
    # pelvis: hips give left, pelvis -> trunk top gives up
    def trunk_top(w):
        return w["neck"] if "neck" in w else 0.5 * (w["left_shoulder"] + w["right_shoulder"])

    F_rest = _frame(rest[J["left_hip"]] - rest[J["right_hip"]], rest[J["neck"]] - rest[J["pelvis"]])
    F_t = _frame(world["left_hip"] - world["right_hip"], trunk_top(world) - world["pelvis"])
    Rw[:, 0] = F_t @ F_rest.T
    # trunk: shoulders give left, pelvis -> neck up; the rotation relative to the pelvis is
    # spread evenly over spine1..3
    Fs_rest = _frame(rest[J["left_shoulder"]] - rest[J["right_shoulder"]], rest[J["neck"]] - rest[J["spine1"]])
    Fs_t = _frame(world["left_shoulder"] - world["right_shoulder"], trunk_top(world) - world["pelvis"])
    R_trunk = Fs_t @ Fs_rest.T
    rel = np.einsum("tji,tjk->tik", Rw[:, 0], R_trunk)
    rv_third = matrix_to_rotvec(rel) / 3.0
    from rangebench.bodies.skeleton import rotvec_to_matrix

    R_third = rotvec_to_matrix(rv_third)
    local = np.zeros((T, 22, 3, 3))
    local[:] = np.eye(3)
    local[:, 0] = Rw[:, 0]
    for jn in ("spine1", "spine2", "spine3"):
        j = J[jn]
        local[:, j] = R_third
        Rw[:, j] = Rw[:, PARENTS[j]] @ R_third
    for jn in ("left_hip", "right_hip"):
        Rw[:, J[jn]] = Rw[:, 0]  # placeholders until their swing below
    swing = dict(_SWING)
    order = [j for j in range(1, 22) if j not in (J["spine1"], J["spine2"], J["spine3"])]
    for j in order:
        jn = [k for k, v in J.items() if v == j][0]
        Rp = Rw[:, PARENTS[j]]
        child = swing.get(jn)
        if jn == "head" and head_R is not None:
            Rw[:, j] = head_R
        elif child is not None and jn in world and child in world:
            d_rest = rest[J[child]] - rest[j]
            if jn in _DELTA_SWING and rest_cap is not None and jn in rest_cap and child in rest_cap:
                d_rest = rest_cap[child] - rest_cap[jn]
            d_now = np.einsum("tij,j->ti", Rp, d_rest)
            d_t = world[child] - world[jn]
            Rw[:, j] = _align(d_now, d_t) @ Rp
        else:
            Rw[:, j] = Rp
        local[:, j] = np.einsum("tji,tjk->tik", Rp, Rw[:, j])
    rv = matrix_to_rotvec(local)
    go, bp = rv[:, 0], rv[:, 1:]
    # root path: the captured hips' midpoint, scaled by leg length (SMPL-X's over the capture's)
    leg_rest = (np.linalg.norm(rest[J["left_knee"]] - rest[J["left_hip"]])
                + np.linalg.norm(rest[J["left_ankle"]] - rest[J["left_knee"]]))
    leg_cap = np.median(np.linalg.norm(world["left_knee"] - world["left_hip"], axis=-1)
                        + np.linalg.norm(world["left_ankle"] - world["left_knee"], axis=-1))
    mid_t = 0.5 * (world["left_hip"] + world["right_hip"]) * (leg_rest / max(float(leg_cap), 1e-6))
    mid_rest = 0.5 * (rest[J["left_hip"]] + rest[J["right_hip"]])
    # the SMPL-X pelvis sits above its hip joints: place it from the captured hips
    tr = mid_t - np.einsum("tij,j->ti", Rw[:, 0], mid_rest - rest[J["pelvis"]]) - rest[J["pelvis"]]
    tr[:, [0, 2]] -= tr[0, [0, 2]]
    joints = forward_kinematics(go, bp, tr, skel)
    tr[:, 1] -= sole_heights(joints, skel).min()
    return go, bp, tr
