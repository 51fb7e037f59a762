"""Characters as per-frame layers: avatars (a body posed through an intent motion,
rendered in 3D from the drone camera) and cutouts (real-person RGBA frames standing as
billboards at their anchor, scaled from the geometry)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rangebench import camera
from rangebench.place import blend
from rangebench.place.compose import Layer
from rangebench.types import CameraModel, CameraPose, Placement

ALPHA_ON = 0.5  # source alpha counted as the person's silhouette


class AvatarCharacter:
    """A placed avatar: ``posed`` is a ``bodies.PosedSequence`` covering the sequence."""

    def __init__(self, placement: Placement, posed, renderer, light, path_m: np.ndarray | None = None):
        self.placement, self.posed, self.renderer, self.light = placement, posed, renderer, light
        # optional per-frame anchor (n, 3) relative to frame_start: a subject moving across the ground
        self.path_m = None if path_m is None else np.asarray(path_m, float)

    def layer(self, frame: int, cam: CameraModel, pose: CameraPose) -> Layer | None:
        from rangebench.bodies.rendering import character_to_world, render_character

        p = self.placement
        t = (frame - p.frame_start) % self.posed.n_frames
        anchor = (np.asarray(p.anchor_world_m, float) if self.path_m is None
                  else self.path_m[min(frame - p.frame_start, len(self.path_m) - 1)])
        got = render_character(self.renderer, self.posed, t, anchor, p.yaw_rad, cam, pose, self.light)
        if got is None:
            return None
        res, kpx, kvis, kworld = got
        # the foot point follows the motion's own root drift: under the ankles' midpoint
        foot = np.array([*kworld[15:17, :2].mean(axis=0), anchor[2]])
        verts = character_to_world(self.posed.vertices(t), anchor, p.yaw_rad)
        return Layer(p.character_id, res.rgba[..., :3], res.rgba[..., 3].astype(np.float32) / 255.0,
                     res.depth_m, res.viewport, kpx, kvis, pose.world_to_cam(kworld)[:, 2], foot, verts)


@dataclass(frozen=True)
class CutoutFrames:
    """A cutout prepared for placement: per-frame RGBA (T, H, W, 4), keypoints (T, 17, 3)
    (x, y, confidence in the cutout frame), foot points (T, 2) and the standing person's
    height in source pixels (median over frames, so raised arms do not rescale it)."""

    rgba: np.ndarray
    keypoints: np.ndarray
    foot_src: np.ndarray
    person_height_src_px: float
    height_m: float

    @classmethod
    def from_cutout(cls, cutout) -> "CutoutFrames":
        rgba = np.asarray(cutout.frames_rgba, np.uint8)
        kp = np.asarray(cutout.keypoints, float)
        feet, heights = [], []
        for t in range(len(rgba)):
            ys, xs = np.nonzero(rgba[t, ..., 3] >= 255 * ALPHA_ON)
            if len(ys) == 0:
                feet.append((rgba.shape[2] / 2, rgba.shape[1]))
                heights.append(np.nan)
                continue
            bottom = float(ys.max() + 1)
            ank = kp[t, 15:17]
            x = float(ank[:, 0].mean()) if (ank[:, 2] > 0.3).all() else float(xs.mean())
            feet.append((x, bottom))
            heights.append(bottom - float(ys.min()))
        return cls(rgba, kp, np.asarray(feet, float), float(np.nanmedian(heights)), float(cutout.meta.get("height_m", 1.75)))


class CutoutCharacter:
    """A placed cutout: frames loop back and forth (no jump) over the sequence."""

    def __init__(self, placement: Placement, frames: CutoutFrames, soften_px: float = 0.6):
        self.placement, self.frames, self.soften_px = placement, frames, soften_px

    def _t(self, frame: int) -> int:
        n = len(self.frames.rgba)
        if n == 1:
            return 0
        k = (frame - self.placement.frame_start) % (2 * n - 2)
        return k if k < n else 2 * n - 2 - k

    def layer(self, frame: int, cam: CameraModel, pose: CameraPose) -> Layer | None:
        p, cf = self.placement, self.frames
        t = self._t(frame)
        anchor = np.asarray(p.anchor_world_m, float)
        h_m = cf.height_m
        pf = camera.project(cam, pose, np.stack([anchor, anchor + [0, 0, h_m]]))
        if not pf.in_front.all():
            return None
        foot_px, head_px = pf.uv_px[0], pf.uv_px[1]
        z = float(pf.depth_m[0])
        width_scale = (cam.fx / z) * (h_m / cf.person_height_src_px)
        bb = blend.billboard(cf.rgba[t], cf.keypoints[t], cf.foot_src[t], cf.person_height_src_px, foot_px,
                             head_px - foot_px, width_scale, self.soften_px, cam.width_px, cam.height_px)
        if bb is None or not (bb.alpha > 0).any():
            return None
        depth = np.where(bb.alpha > 0, z, np.inf).astype(np.float32)
        kxy = bb.keypoints_px
        conf = cf.keypoints[t, :, 2]
        inside = (kxy[:, 0] >= 0) & (kxy[:, 0] < cam.width_px) & (kxy[:, 1] >= 0) & (kxy[:, 1] < cam.height_px)
        # a cutout's keypoint the pose model was not confident about is not labelled
        vis = np.where(inside & (conf > 0.3), 2, 0)
        return Layer(p.character_id, bb.rgb, bb.alpha, depth, bb.viewport, kxy, vis, np.full(17, z), anchor,
                     self._shadow_points(t, anchor, pose, cam, z))

    def _shadow_points(self, t: int, anchor, pose: CameraPose, cam: CameraModel, z: float) -> np.ndarray:
        """The silhouette as points on a vertical plane through the anchor facing the
        camera (a cutout has no depth), in world metres."""
        cf = self.frames
        m_per_px = cf.height_m / cf.person_height_src_px
        # sample the silhouette about once per destination pixel
        stride = max(1, int(np.floor(z / cam.fx / m_per_px)))
        a = cf.rgba[t, ::stride, ::stride, 3] >= 255 * ALPHA_ON
        ys, xs = np.nonzero(a)
        if len(ys) == 0:
            return np.zeros((0, 3))
        sx, sy = xs * stride + 0.5 * stride, ys * stride + 0.5 * stride
        view = anchor - pose.position_m
        right = np.array([view[1], -view[0], 0.0])
        right /= max(np.linalg.norm(right), 1e-9)
        fx, fy = cf.foot_src[t]
        along = (sx - fx) * m_per_px
        up = (fy - sy) * m_per_px
        return anchor + along[:, None] * right + up[:, None] * np.array([0.0, 0.0, 1.0])
