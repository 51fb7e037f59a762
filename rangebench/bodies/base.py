"""Body backend interface, posed sequences, linear blend skinning and clothing colours.

A ``Body`` turns a ``Motion`` into a ``PosedSequence``: a fixed triangle topology with
per-vertex clothing colours and, per frame, vertices and COCO-17 keypoints in the
character frame (z up, facing +y, feet on z = 0, metres).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from rangebench.bodies.skeleton import JOINT_NAMES, N_JOINTS, J
from rangebench.types import Motion

# Parts for clothing colours, keyed by the SMPL-X joint that dominates a vertex.
_PART_OF_JOINT = {
    "pelvis": "trousers", "left_hip": "trousers", "right_hip": "trousers",
    "left_knee": "trousers", "right_knee": "trousers",
    "left_ankle": "shoes", "right_ankle": "shoes", "left_foot": "shoes", "right_foot": "shoes",
    "spine1": "shirt", "spine2": "shirt", "spine3": "shirt", "left_collar": "shirt", "right_collar": "shirt",
    "left_shoulder": "shirt", "right_shoulder": "shirt", "left_elbow": "sleeve", "right_elbow": "sleeve",
    "left_wrist": "skin", "right_wrist": "skin", "neck": "skin", "head": "head",
}

_SKIN = [(255, 224, 196), (234, 192, 160), (198, 146, 112), (160, 110, 78), (112, 74, 50), (78, 52, 38)]
_HAIR = [(30, 24, 20), (60, 40, 25), (105, 70, 40), (170, 130, 80), (120, 115, 110), (20, 20, 22)]
_SHIRT = [(200, 40, 40), (40, 80, 170), (240, 240, 235), (30, 30, 35), (60, 140, 70), (240, 200, 40),
          (120, 60, 140), (230, 120, 40), (90, 150, 200), (150, 150, 150), (200, 90, 130)]
_TROUSERS = [(40, 60, 110), (30, 30, 35), (120, 105, 80), (90, 90, 95), (60, 70, 50), (150, 130, 100)]
_SHOES = [(240, 240, 240), (25, 25, 25), (90, 60, 40), (60, 60, 70), (180, 50, 50)]


@dataclass(frozen=True)
class Palette:
    """Clothing colours (RGB uint8 triples) of one character; ``long_sleeves`` and
    ``shorts`` choose whether forearms / shins show skin."""

    skin: tuple[int, int, int]
    hair: tuple[int, int, int]
    shirt: tuple[int, int, int]
    trousers: tuple[int, int, int]
    shoes: tuple[int, int, int]
    long_sleeves: bool = False
    shorts: bool = False

    @classmethod
    def sample(cls, rng: np.random.Generator) -> "Palette":
        """A plausible outfit drawn from ``rng``."""
        pick = lambda options: tuple(int(c) for c in options[rng.integers(len(options))])  # noqa: E731
        return cls(pick(_SKIN), pick(_HAIR), pick(_SHIRT), pick(_TROUSERS), pick(_SHOES),
                   bool(rng.random() < 0.4), bool(rng.random() < 0.15))


def clothing_colors(joint_of_vertex: np.ndarray, rest_vertices_smplx: np.ndarray, rest_joints: np.ndarray,
                    palette: Palette, rng: np.random.Generator | None = None) -> np.ndarray:
    """Per-vertex RGBA (V, 4) uint8 from the dominant SMPL-X joint of each vertex.

    ``rest_vertices_smplx`` (V, 3) and ``rest_joints`` (22, 3) in the SMPL-X rest frame
    (x left, y up, z forward): hair covers the top and back of the head, the face stays
    skin; a little per-vertex shading noise keeps large areas from looking flat.
    """
    part = np.array([_PART_OF_JOINT[JOINT_NAMES[j]] for j in range(N_JOINTS)])[joint_of_vertex]
    v = rest_vertices_smplx
    head = rest_joints[J["head"]]
    is_head = part == "head"
    hair = is_head & ((v[:, 1] > head[1] + 0.085) | ((v[:, 2] < head[2] - 0.02) & (v[:, 1] > head[1] - 0.02)))
    col = np.zeros((len(v), 3))
    col[:] = palette.skin
    col[part == "shirt"] = palette.shirt
    col[part == "sleeve"] = palette.shirt if palette.long_sleeves else palette.skin
    col[part == "trousers"] = palette.trousers
    if palette.shorts:
        knee_y = 0.5 * (rest_joints[J["left_knee"], 1] + rest_joints[J["right_knee"], 1])
        col[(part == "trousers") & (v[:, 1] < knee_y + 0.08)] = palette.skin
    col[part == "shoes"] = palette.shoes
    col[hair] = palette.hair
    if rng is not None:
        col *= rng.uniform(0.93, 1.07, (len(v), 1))
    out = np.empty((len(v), 4), np.uint8)
    out[:, :3] = np.clip(col, 0, 255)
    out[:, 3] = 255
    return out


class PosedSequence:
    """A body posed through a motion. ``faces`` (F, 3) int, ``vertex_colors`` (V, 4)
    uint8, ``n_frames``, ``height_m`` (standing height); ``vertices(t)`` (V, 3) and
    ``keypoints_3d(t)`` (17, 3) in the character frame (z up, facing +y, feet on z = 0).
    Frames are computed on demand and the last one is cached. ``coarse`` (optional): a
    lower-detail mesh of the same posed body for characters under ``coarse_below_px``."""

    def __init__(self, faces: np.ndarray, vertex_colors: np.ndarray, n_frames: int, height_m: float,
                 vertices_fn: Callable[[int], np.ndarray], keypoints_fn: Callable[[int], np.ndarray],
                 name: str = "", motion: Motion | None = None):
        self.faces = np.asarray(faces, np.int32)
        self.vertex_colors = np.asarray(vertex_colors, np.uint8)
        self.n_frames = int(n_frames)
        self.height_m = float(height_m)
        self.name = name
        self.motion = motion
        self._vfn, self._kfn = vertices_fn, keypoints_fn
        self._cache: tuple[int, np.ndarray] | None = None
        # optional lower-detail version of the same posed body (same motion, outfit and
        # keypoints) for characters drawn under ``coarse_below_px`` tall
        self.coarse: PosedSequence | None = None
        self.coarse_below_px = 0.0

    def _check(self, t: int) -> int:
        t = int(t)
        if not 0 <= t < self.n_frames:
            raise IndexError(f"frame {t} outside the posed sequence of {self.n_frames} frames")
        return t

    def vertices(self, t: int) -> np.ndarray:
        """(V, 3) metres, character frame."""
        t = self._check(t)
        if self._cache is None or self._cache[0] != t:
            self._cache = (t, self._vfn(t))
        return self._cache[1]

    def keypoints_3d(self, t: int) -> np.ndarray:
        """(17, 3) COCO keypoints, metres, character frame."""
        return self._kfn(self._check(t))


class Body:
    """A body backend. ``pose(motion, frames=None, *, height_m=None, palette_seed=None)``."""

    name: str = "body"

    def pose(self, motion: Motion, frames=None, *, height_m: float | None = None,
             palette_seed: int | None = None) -> PosedSequence:  # pragma: no cover - interface
        raise NotImplementedError


def select_frames(motion: Motion, frames) -> Motion:
    """The sub-motion at frame indices ``frames`` (None: all)."""
    if frames is None:
        return motion
    idx = np.asarray(list(frames) if not isinstance(frames, slice) else range(motion.n_frames)[frames], int)
    if idx.size == 0 or idx.min() < 0 or idx.max() >= motion.n_frames:
        raise ValueError(f"frames must index the motion's {motion.n_frames} frames")
    return Motion(motion.global_orient[idx], motion.body_pose[idx], motion.transl[idx], motion.betas,
                  motion.fps, motion.intent, motion.name)


def palette_rng(motion: Motion, palette_seed: int | None) -> np.random.Generator:
    """The generator of a character's outfit: from ``palette_seed``, else from the motion name."""
    if palette_seed is None:
        import zlib

        palette_seed = zlib.crc32(motion.name.encode())
    return np.random.default_rng(int(palette_seed))


class LinearBlendSkin:
    """Linear blend skinning with sparse weights.

    ``rest_vertices`` (V, 3), ``bone_index`` / ``bone_weight`` (V, K) (weights sum to 1),
    ``bind_positions`` (B, 3): the rest position each bone rotates about. ``apply(R, p)``
    with bone world rotations ``R`` (B, 3, 3) and posed bone positions ``p`` (B, 3)
    gives ``sum_k w_k (R_b (v - bind_b) + p_b)``.
    """

    def __init__(self, rest_vertices, bone_index, bone_weight, bind_positions):
        from scipy.sparse import csr_matrix

        self.rest = np.asarray(rest_vertices, np.float64)
        V, K = np.shape(bone_index)
        B = len(bind_positions)
        w = np.asarray(bone_weight, np.float64)
        w = w / np.maximum(w.sum(1, keepdims=True), 1e-12)
        self.W = csr_matrix((w.ravel(), (np.repeat(np.arange(V), K), np.asarray(bone_index).ravel())), shape=(V, B))
        self.bind = np.asarray(bind_positions, np.float64)

    def apply(self, R: np.ndarray, p: np.ndarray) -> np.ndarray:
        A = np.concatenate([R, (p - np.einsum("bij,bj->bi", R, self.bind))[..., None]], axis=-1)  # (B, 3, 4)
        M = (self.W @ A.reshape(len(A), 12)).reshape(-1, 3, 4)
        return np.einsum("vij,vj->vi", M[:, :, :3], self.rest) + M[:, :, 3]


def decimate_skinned(rest_vertices: np.ndarray, faces: np.ndarray, bone_index: np.ndarray, bone_weight: np.ndarray,
                     n_faces: int):
    """Quadric-decimate a skinned mesh to about ``n_faces`` triangles; each new vertex
    takes the skinning of its nearest original vertex. Returns ``(vertices, faces,
    bone_index, bone_weight, nearest_original_index)``."""
    import fast_simplification
    from scipy.spatial import cKDTree

    rest = np.asarray(rest_vertices, np.float64)
    f = np.asarray(faces, np.int32)
    if len(f) <= n_faces:
        return rest, f, np.asarray(bone_index), np.asarray(bone_weight), np.arange(len(rest))
    pts, nf = fast_simplification.simplify(rest.astype(np.float32), f, target_reduction=1 - n_faces / len(f))
    nn = cKDTree(rest).query(pts)[1]
    return pts.astype(np.float64), nf.astype(np.int32), np.asarray(bone_index)[nn], np.asarray(bone_weight)[nn], nn
