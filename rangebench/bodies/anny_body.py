"""anny backend: a realistic MakeHuman-derived body (NAVER's anny), retargeted from SMPL-X.

Building the anny model takes ~5 s with its cache (minutes and ~790 MB without), so we
build it once, offline, into a small low-poly asset (``avatars/bodies/anny_lowpoly.npz``,
shipped; rebuild with ``build_anny_asset``): a few phenotype presets (rest vertices and
bone heads), quadric-decimated topologies, skinning weights, and anny's COCO keypoint
regressor mapped onto the low-poly vertices. Posing is then our own numpy linear blend
skinning: every anny bone takes the world rotation of the SMPL-X joint that drives its
segment, corrected for the rest-pose difference (anny rests in an A-pose, SMPL-X in a
T-pose), and the feet are put back on the floor frame by frame.

anny's code is Apache-2.0 and its MakeHuman-derived data CC0, so the derived asset can
be shipped.
"""

from __future__ import annotations

import logging
from functools import lru_cache
from pathlib import Path

import numpy as np

from rangebench.bodies.base import (
    Body,
    LinearBlendSkin,
    Palette,
    PosedSequence,
    clothing_colors,
    palette_rng,
    select_frames,
)
from rangebench.bodies.skeleton import JOINT_NAMES, N_JOINTS, PARENTS, J, forward_kinematics, skeleton, sole_heights
from rangebench.env import PROJECT_ROOT
from rangebench.errors import RangebenchError, file_error
from rangebench.types import Motion

log = logging.getLogger(__name__)

ASSET_PATH = PROJECT_ROOT / "avatars" / "bodies" / "anny_lowpoly.npz"
ASSET_VERSION = 1
# Phenotype presets (anny phenotype parameters in [0, 1]).
PRESETS: dict[str, dict[str, float]] = {
    "neutral": {},
    "man": {"gender": 1.0, "age": 0.5, "muscle": 0.55, "weight": 0.5, "height": 0.6},
    "woman": {"gender": 0.0, "age": 0.5, "muscle": 0.4, "weight": 0.45, "height": 0.45},
    "heavy": {"gender": 0.7, "age": 0.7, "muscle": 0.4, "weight": 0.85, "height": 0.5},
    "slim": {"gender": 0.3, "age": 0.4, "muscle": 0.5, "weight": 0.25, "height": 0.55},
}
LOD_FACES = {"high": 8000, "low": 2500}

# anny rests z-up facing -y with the subject's left at +x; SMPL-X is x left, y up, z forward.
_SMPLX_FROM_ANNY = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])


def _joint_of_bone(label: str) -> str:
    """The SMPL-X joint whose rotation drives an anny bone."""
    side = "left" if label.endswith(".L") else "right" if label.endswith(".R") else ""
    base = label.split(".")[0]
    if base in ("root", "pelvis", "spine05"):
        return "pelvis"
    table = {"upperleg01": "hip", "upperleg02": "hip", "lowerleg01": "knee", "lowerleg02": "knee",
             "foot": "ankle", "clavicle": "collar", "shoulder01": "collar", "upperarm01": "shoulder",
             "upperarm02": "shoulder", "lowerarm01": "elbow", "lowerarm02": "elbow", "wrist": "wrist"}
    if base in table:
        return f"{side}_{table[base]}"
    if base.startswith("toe"):
        return f"{side}_foot"
    if base.startswith(("finger", "metacarpal")):
        return f"{side}_wrist"
    return {"spine04": "spine1", "spine03": "spine2", "spine02": "spine3", "spine01": "spine3",
            "neck01": "neck", "neck02": "neck", "neck03": "neck", "head": "head", "eye": "head"}[base]


# Segment of each SMPL-X joint in anny: (bone at the joint, bone at the child joint).
_SEGMENTS = {"pelvis": ("spine05", "spine04"), "spine1": ("spine04", "spine03"), "spine2": ("spine03", "spine02"),
             "spine3": ("spine02", "neck01"), "neck": ("neck01", "head")}
for _s in ("L", "R"):
    _n = "left" if _s == "L" else "right"
    _SEGMENTS.update({
        f"{_n}_hip": (f"upperleg01.{_s}", f"lowerleg01.{_s}"), f"{_n}_knee": (f"lowerleg01.{_s}", f"foot.{_s}"),
        f"{_n}_ankle": (f"foot.{_s}", f"toe3-1.{_s}"), f"{_n}_collar": (f"clavicle.{_s}", f"upperarm01.{_s}"),
        f"{_n}_shoulder": (f"upperarm01.{_s}", f"lowerarm01.{_s}"), f"{_n}_elbow": (f"lowerarm01.{_s}", f"wrist.{_s}"),
    })
# SMPL-X child joint of each segment (same keys).
_CHILD = {"pelvis": "spine1", "spine1": "spine2", "spine2": "spine3", "spine3": "neck", "neck": "head"}
for _n in ("left", "right"):
    _CHILD.update({f"{_n}_hip": f"{_n}_knee", f"{_n}_knee": f"{_n}_ankle", f"{_n}_ankle": f"{_n}_foot",
                   f"{_n}_collar": f"{_n}_shoulder", f"{_n}_shoulder": f"{_n}_elbow", f"{_n}_elbow": f"{_n}_wrist"})


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking direction a to direction b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -0.9999:
        return -np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1 + c)


def build_anny_asset(path: str | Path = ASSET_PATH) -> Path:
    """Build the low-poly anny asset from the anny package (needs torch; ~5 s with anny's
    cache under ``ANNY_CACHE_DIR``, minutes and ~790 MB of cache the first time)."""
    import anny
    import fast_simplification
    import torch
    from scipy.spatial import cKDTree

    from rangebench import progress
    from rangebench.runio import atomic_path

    progress.message("building the anny body model (first time only: minutes; cached afterwards)")
    model = anny.Anny()
    faces = model.get_triangular_faces().cpu().numpy().astype(np.int32)
    labels = list(model.bone_labels)
    parents = np.array(model.bone_parents, int)
    reg = anny.KeypointsRegressor.coco(model)
    W_full = reg.regression_weights.cpu().numpy()[:17].astype(np.float64)
    verts, heads = {}, {}
    with torch.no_grad():
        for name, ph in PRESETS.items():
            out = model(pose_parameters=None, phenotype_kwargs=dict(ph))
            verts[name] = out["vertices"][0].cpu().numpy().astype(np.float64) @ _SMPLX_FROM_ANNY.T
            heads[name] = out["bone_poses"][0, :, :3, 3].cpu().numpy().astype(np.float64) @ _SMPLX_FROM_ANNY.T
    vbi = model.vertex_bone_indices.cpu().numpy()
    vbw = model.vertex_bone_weights.cpu().numpy().astype(np.float64)
    data: dict[str, np.ndarray] = {
        "version": np.array(ASSET_VERSION), "bone_labels": np.array(labels), "parents": parents,
        "presets": np.array(list(PRESETS)), "heads": np.stack([heads[n] for n in PRESETS]).astype(np.float32)}
    neutral = verts["neutral"]
    for lod, n_faces in LOD_FACES.items():
        pts, f = fast_simplification.simplify(neutral.astype(np.float32), faces, target_reduction=1 - n_faces / len(faces))
        nn = cKDTree(neutral).query(pts)[1]
        top = np.argsort(-vbw[nn], axis=1)[:, :4]
        bi = np.take_along_axis(vbi[nn], top, 1)
        bw = np.take_along_axis(vbw[nn], top, 1)
        bw /= bw.sum(1, keepdims=True)
        # keypoint regressor: move each full-res weight onto its nearest low-poly vertex
        back = cKDTree(pts).query(neutral)[1]
        W = np.zeros((17, len(pts)))
        for k in range(17):
            np.add.at(W[k], back, W_full[k])
        data[f"{lod}_faces"] = f.astype(np.int32)
        data[f"{lod}_verts"] = np.stack([pts + (verts[n][nn] - neutral[nn]) for n in PRESETS]).astype(np.float32)
        data[f"{lod}_bone_index"] = bi.astype(np.int16)
        data[f"{lod}_bone_weight"] = bw.astype(np.float32)
        data[f"{lod}_kpt_regressor"] = W.astype(np.float32)
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **data)
    return path


@lru_cache(maxsize=2)
def _load_asset(path: str) -> dict[str, np.ndarray]:
    p = Path(path)
    if not p.exists():
        raise file_error(p, "anny body asset missing; rebuild it with "
                            "`python -c 'from rangebench.bodies.anny_body import build_anny_asset; build_anny_asset()'`")
    try:
        with np.load(p, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except Exception as e:
        raise file_error(p, f"not a readable anny asset ({e.__class__.__name__}: {e})") from None
    if int(d.get("version", -1)) != ASSET_VERSION:
        raise file_error(p, f"anny asset version {d.get('version')} != {ASSET_VERSION}; rebuild it")
    return d


class AnnyBody(Body):
    """``AnnyBody(lod="high" | "low", preset=None | name, asset=path, auto_lod=True)``.
    Without a preset each character draws one from its palette seed. With ``auto_lod``
    a "high" sequence carries the "low" mesh as ``coarse``: ``render_character`` draws
    it for characters under ``COARSE_BELOW_PX`` tall (~40% less render time there, and
    at that size the meshes cover the same pixels)."""

    name = "anny"
    COARSE_BELOW_PX = 100.0

    def __init__(self, lod: str = "high", preset: str | None = None, asset: str | Path | None = None,
                 auto_lod: bool = True):
        if lod not in LOD_FACES:
            raise RangebenchError(f"anny lod must be one of {', '.join(LOD_FACES)}, got {lod!r}")
        self.lod = lod
        self.auto_lod = bool(auto_lod)
        self.asset = _load_asset(str(asset or ASSET_PATH))
        presets = [str(p) for p in self.asset["presets"]]
        if preset is not None and preset not in presets:
            raise RangebenchError(f"anny preset must be one of {', '.join(presets)}, got {preset!r}")
        self.preset = preset
        self.labels = [str(b) for b in self.asset["bone_labels"]]
        self.parents = self.asset["parents"].astype(int)
        self.jmap = np.array([J[_joint_of_bone(b)] for b in self.labels])
        self._presets = presets

    def _rig(self, preset_index: int, lod: str):
        a = self.asset
        heads = a["heads"][preset_index].astype(np.float64)
        rest = a[f"{lod}_verts"][preset_index].astype(np.float64)
        bi = a[f"{lod}_bone_index"].astype(np.int64)
        bw = a[f"{lod}_bone_weight"].astype(np.float64)
        idx = {b: i for i, b in enumerate(self.labels)}
        ref = skeleton(None)
        # rest-pose correction per SMPL-X joint: anny segment direction -> SMPL-X segment direction
        C = np.broadcast_to(np.eye(3), (N_JOINTS, 3, 3)).copy()
        for j, (b0, b1) in _SEGMENTS.items():
            d_anny = heads[idx[b1]] - heads[idx[b0]]
            d_smplx = ref.joints_m[J[_CHILD[j]]] - ref.joints_m[J[j]]
            C[J[j]] = _align(d_anny, d_smplx)
        # the wrist, foot and head inherit the correction of their parent segment
        for j in ("left_wrist", "right_wrist", "left_foot", "right_foot", "head"):
            C[J[j]] = C[PARENTS[J[j]]]
        dominant = self.jmap[np.take_along_axis(bi, np.argmax(bw, 1)[:, None], 1)[:, 0]]
        joints_rest = np.stack([heads[idx[_SEGMENTS[n][0]]] if n in _SEGMENTS else heads[idx[{
            "left_wrist": "wrist.L", "right_wrist": "wrist.R", "left_foot": "toe3-1.L", "right_foot": "toe3-1.R",
            "head": "head"}[n]]] for n in JOINT_NAMES])
        feet = np.isin(dominant, [J["left_ankle"], J["right_ankle"], J["left_foot"], J["right_foot"]])
        return heads, rest, bi, bw, C, dominant, joints_rest, feet

    def pose(self, motion: Motion, frames=None, *, height_m: float | None = None,
             palette_seed: int | None = None) -> PosedSequence:
        """Pose the anny body through an SMPL-X motion (optionally the subset ``frames``)."""
        motion = select_frames(motion, frames)
        rng = palette_rng(motion, palette_seed)
        palette = Palette.sample(rng)
        pi = self._presets.index(self.preset) if self.preset else int(rng.integers(len(self._presets)))
        skel = skeleton(motion.betas)
        jw, Rw = forward_kinematics(motion.global_orient, motion.body_pose, motion.transl, skel, with_rotations=True)
        ps = self._sequence(self.lod, pi, motion, skel, jw, Rw, palette, rng, height_m)
        if self.auto_lod and self.lod == "high":
            coarse = self._sequence("low", pi, motion, skel, jw, Rw, palette,
                                    np.random.default_rng(int(rng.integers(2 ** 31))), height_m)
            # one set of ground-truth keypoints whichever mesh is drawn
            coarse._kfn = ps.keypoints_3d
            ps.coarse, ps.coarse_below_px = coarse, self.COARSE_BELOW_PX
        return ps

    def _sequence(self, lod, pi, motion, skel, jw, Rw, palette, rng, height_m) -> PosedSequence:
        heads, rest, bi, bw, C, dominant, joints_rest, feet = self._rig(pi, lod)
        lbs = LinearBlendSkin(rest, bi, bw, heads)
        lift = np.maximum(sole_heights(jw, skel), 0.0)
        G = Rw[:, self.jmap] @ C[self.jmap]  # (T, B, 3, 3) bone world rotations
        floor = float(rest[:, 1].min())
        top = float(rest[:, 1].max())
        # root motion in anny's proportions (its pelvis height over SMPL-X's)
        ratio = (heads[0, 1] - floor) / (skel.joints_m[0, 1] - skel.floor_y_m)
        root = heads[0] + (jw[:, 0] - skel.joints_m[0]) * ratio
        T, B = G.shape[:2]
        P = np.empty((T, B, 3))
        P[:, 0] = root
        for b in range(1, B):
            p = self.parents[b]
            P[:, b] = P[:, p] + G[:, p] @ (heads[b] - heads[p])
        scale = 1.0 if height_m is None else float(height_m) / (top - floor)
        M = np.array([[-1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])  # SMPL-X -> character frame
        Wk = self.asset[f"{lod}_kpt_regressor"].astype(np.float64)

        def verts(t: int) -> np.ndarray:
            v = lbs.apply(G[t], P[t]) @ M.T
            v[:, 2] += lift[t] - v[feet, 2].min()  # lowest foot on the floor (plus any jump)
            return v * scale

        colors = clothing_colors(dominant, rest, joints_rest, palette, rng)
        ps = PosedSequence(self.asset[f"{lod}_faces"], colors, T, (top - floor) * scale, verts,
                           lambda t: Wk @ ps.vertices(t), name=f"anny:{motion.name}", motion=motion)
        return ps
