"""mannequin-x backend: a numpy-only SMPL-X-driven doll, dressed with clothing colours.

mannequin-x uses the SMPL-X skeleton of the same betas (its shape table is the one in
``skeleton.py``), so SMPL-X motions drive it without retargeting and its keypoints are
the FK keypoints. The "wooden" doll is skinned; we skin it with our sparse LBS
(~10x faster than the package's dense einsum). "convex" kinds are rigid links.
"""

from __future__ import annotations

import numpy as np

from rangebench.bodies.base import (
    Body,
    LinearBlendSkin,
    Palette,
    PosedSequence,
    clothing_colors,
    decimate_skinned,
    palette_rng,
    select_frames,
)
from rangebench.bodies.keypoints import coco_keypoints_3d
from rangebench.bodies.skeleton import N_JOINTS, rotvec_to_matrix, skeleton, to_character_frame
from rangebench.types import Motion


class MannequinBody(Body):
    """``MannequinBody(kind="wooden" | "convex", lod=0..2 for convex, n_faces=8000)``.
    The wooden doll (48k triangles) is decimated to ``n_faces`` (None: full), which is
    plenty for a person 20-300 px tall and ~8x cheaper to rasterise."""

    name = "mannequin"

    def __init__(self, kind: str = "wooden", lod: int | None = None, n_faces: int | None = 8000):
        if kind not in ("wooden", "convex"):
            raise ValueError(f"mannequin kind must be 'wooden' or 'convex', got {kind!r}")
        self.kind = kind
        self.lod = lod if kind == "convex" else None
        self.n_faces = n_faces
        self._cache: dict = {}

    def _model(self, betas: np.ndarray):
        from mannequin import Mannequin

        key = tuple(np.round(betas, 6))
        m = self._cache.get(key)
        if m is None:
            m = Mannequin(self.kind, lod=self.lod, shape=np.asarray(betas, np.float32))
            if len(self._cache) > 16:
                self._cache.clear()
            self._cache[key] = m
        return m

    def pose(self, motion: Motion, frames=None, *, height_m: float | None = None,
             palette_seed: int | None = None) -> PosedSequence:
        """Pose the doll through ``motion`` (optionally the frame subset ``frames``)."""
        motion = select_frames(motion, frames)
        betas = np.asarray(motion.betas, float)[:10]
        m = self._model(betas)
        skel = skeleton(betas)
        T = motion.n_frames
        # mannequin-x rotates the root about the origin; SMPL-X rotates it about the pelvis.
        Rg = rotvec_to_matrix(motion.global_orient)
        j0 = skel.joints_m[0]
        gt = motion.transl + j0 - Rg @ j0
        pose = m.rest_pose(batch_dims=(T,), dtype=np.float64)
        pose.update(body_pose=motion.body_pose, global_rotation=motion.global_orient, global_translation=gt,
                    shape=np.broadcast_to(betas.astype(np.float64), (T, 10)).copy())
        scale = 1.0 if height_m is None else float(height_m) / skel.height_m
        rng = palette_rng(motion, palette_seed)
        palette = Palette.sample(rng)
        if m.skinned:
            ident = m._identity  # the doll's shaped bind mesh (mannequin-x has no public accessor)
            rest_v, faces, bi, bw = ident["skin_vertices"], m.faces, m._skin_joint_indices, m._skin_weights
            if self.n_faces:
                rest_v, faces, bi, bw, _ = decimate_skinned(rest_v, faces, bi, bw, self.n_faces)
            lbs = LinearBlendSkin(rest_v, bi, bw, ident["skin_bind_positions"])
            joints = m.joint_transforms(pose)  # (T, 54, 4, 4)
            dominant = np.take_along_axis(bi, np.argmax(bw, 1)[:, None], 1)[:, 0]

            def verts(t: int) -> np.ndarray:
                v = lbs.apply(joints[t, :, :3, :3], joints[t, :, :3, 3])
                return to_character_frame(v, skel) * scale
        else:
            rest = m.rest_pose(dtype=np.float64)
            rest_v, faces = m.vertices(rest), m.faces
            w = m._weights
            dominant = np.repeat(np.asarray(w.link_joint_indices), w.link_vertex_counts)

            def verts(t: int) -> np.ndarray:
                return to_character_frame(m.vertices({k: v[t] for k, v in pose.items()}), skel) * scale
        # hand and finger joints (22+) colour as wrists
        dominant = np.where(dominant >= N_JOINTS, np.where(np.asarray(rest_v)[:, 0] > 0, 20, 21), dominant)
        colors = clothing_colors(dominant, np.asarray(rest_v, float), skel.joints_m, palette, rng)
        kp = coco_keypoints_3d(motion) * scale
        return PosedSequence(np.asarray(faces, np.int32), colors, T, skel.height_m * scale, verts,
                             lambda t: kp[t], name=f"mannequin:{motion.name}", motion=motion)
