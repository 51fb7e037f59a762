"""One composite frame: character layers (avatars rendered in 3D, cutout billboards)
depth-tested against the scene, shadowed along the sun, matched to the footage and
blended, with the per-character ground truth measured on what was actually drawn."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rangebench import camera
from rangebench.place import blend
from rangebench.types import CameraModel, CameraPose

# Depth slack (m) so a foot on the ground is not hidden by the ground-level occluders it stands on.
DEPTH_TOLERANCE_M = 0.05
FAINT_ALPHA = 0.05


@dataclass(frozen=True)
class Layer:
    """A character drawn for one frame, before occlusion.

    ``rgb`` (h, w, 3), ``alpha`` (h, w) float in [0, 1], ``depth_m`` (h, w) along the
    optical axis (inf where empty), over ``viewport``; ``kpt_xy_px`` (17, 2),
    ``kpt_vis`` (17,) COCO flags before scene occlusion, ``kpt_depth_m`` (17,);
    ``foot_m`` (3,) the foot point on the ground; ``shadow_m`` (n, 3) dense points of
    the character's body in world metres whose sun shadow is cast.
    """

    character_id: int
    rgb: np.ndarray
    alpha: np.ndarray
    depth_m: np.ndarray
    viewport: tuple[int, int, int, int]
    kpt_xy_px: np.ndarray
    kpt_vis: np.ndarray
    kpt_depth_m: np.ndarray
    foot_m: np.ndarray
    shadow_m: np.ndarray | None = None


@dataclass(frozen=True)
class Drawn:
    """What a layer became in the composite: ``alpha`` (h, w) over ``viewport`` is its
    final visible coverage (after scene occlusion, nearer characters, footage blur);
    ``xyxy_px`` its tight box (None when nothing is visible); ``kpt_vis`` (17,) COCO flags
    after occlusion; ``occluded_fraction`` of its in-image silhouette hidden."""

    character_id: int
    alpha: np.ndarray
    viewport: tuple[int, int, int, int]
    xyxy_px: tuple[float, float, float, float] | None
    full_xyxy_px: tuple[float, float, float, float] | None
    kpt_vis: np.ndarray
    occluded_fraction: float


def _shadow_mask(layer: Layer, cam: CameraModel, pose: CameraPose, sun_direction):
    if layer.shadow_m is None or not len(layer.shadow_m):
        return None
    ground = shadow_points_on(layer, sun_direction)
    pr = camera.project(cam, pose, ground)
    uv = np.where(pr.in_front[:, None], pr.uv_px, np.nan)
    # close gaps between splatted vertices: their spacing in pixels at this range
    px_per_m = cam.fx / max(float(np.nanmedian(pr.depth_m)), 1e-3)
    res = blend.splat_mask(uv, cam.width_px, cam.height_px, radius_px=min(max(0.03 * px_per_m, 1.0), 12.0))
    return res


def shadow_points_on(layer: Layer, sun_direction) -> np.ndarray:
    """The layer's shadow points slid onto the ground plane through its foot point."""
    return blend.shadow_points(layer.shadow_m, sun_direction, float(layer.foot_m[2]))


def compose_frame(frame_rgb: np.ndarray, cam: CameraModel, pose: CameraPose, layers: list[Layer],
                  occluder_depth, sun_direction, look: blend.FootageLook,
                  rng: np.random.Generator, inplace: bool = False) -> tuple[np.ndarray, list[Drawn]]:
    """Composite ``layers`` onto a copy of ``frame_rgb`` (H, W, 3) uint8.

    ``occluder_depth(viewport, max_depth_m) -> (h, w)`` depth of the scene's occluding
    geometry (inf where none; geometry beyond ``max_depth_m`` may be left out). Shadows go first (under every character), then characters far to near.
    Returns the composite and one ``Drawn`` per layer (same order as ``layers``);
    ``inplace`` draws into ``frame_rgb`` itself (saves a full-frame copy).
    """
    out = frame_rgb if inplace else np.array(frame_rgb, copy=True)
    W, H = cam.width_px, cam.height_px
    shadows = [_shadow_mask(l, cam, pose, sun_direction) for l in layers]
    occ = []
    for layer, sh in zip(layers, shadows):
        vp = blend.union_viewport(layer.viewport, sh[1] if sh else None)
        finite = layer.depth_m[np.isfinite(layer.depth_m)]
        reach = 1.5 * float(finite.max()) + 5.0 if finite.size else np.inf  # nothing behind the character matters
        occ.append((vp, np.asarray(occluder_depth(vp, reach), np.float32) if occluder_depth else None))
    # shadows: darken the ground where it is not hidden behind an occluder
    for layer, sh, (ovp, od) in zip(layers, shadows, occ):
        if sh is None:
            continue
        m, vp = sh
        m = blend.cv2.GaussianBlur(m, (0, 0), max(look.blur_sigma_px, 0.6))  # penumbra
        if od is not None:
            ground_depth = blend.plane_depth(cam, pose, vp, float(layer.foot_m[2]))
            m = np.where(ground_depth <= blend.sub_array(od, ovp, vp) + 0.5, m, 0.0)
        blend.darken(out, m, vp, look.shadow_strength)
    order = np.argsort([-float(np.nanmin(l.kpt_depth_m)) if np.isfinite(l.kpt_depth_m).any() else 0.0
                        for l in layers], kind="stable")
    looked: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for i in order:
        layer, (ovp, od) = layers[i], occ[i]
        od_sub = blend.sub_array(od, ovp, layer.viewport) if od is not None else None
        a_vis = blend.occlusion_alpha(layer.alpha, layer.depth_m, od_sub, DEPTH_TOLERANCE_M)
        fx, fy = layer.kpt_xy_px[15:17].mean(axis=0) if np.isfinite(layer.kpt_xy_px[15:17]).all() else (cam.cx, cam.cy)
        dist = float(np.linalg.norm(layer.foot_m - pose.position_m))
        rgb, a = blend.look_like_footage(np.asarray(layer.rgb), a_vis, look, rng, gain=look.vignette(cam, fx, fy),
                                         haze=look.haze(dist))
        blend.blend_over(out, rgb, a, layer.viewport)
        looked[i] = (a, a_vis)
    drawn: list[Drawn | None] = [None] * len(layers)
    nearer: list[int] = []
    for i in order[::-1]:  # near to far: what nearer characters cover is not visible
        layer, (ovp, od) = layers[i], occ[i]
        a, a_vis = looked[i]
        cover = np.zeros(a.shape, np.float32)
        for j in nearer:
            if _intersects(layers[j].viewport, layer.viewport):
                aj = blend.sub_array(looked[j][0], layers[j].viewport, layer.viewport, fill=0.0)
                cover = 1.0 - (1.0 - cover) * (1.0 - aj)
        final = a * (1.0 - cover)
        sl = blend.clip_viewport(layer.viewport, W, H)
        inside = np.zeros(a.shape, bool)
        if sl is not None:
            inside[sl[1]] = True
        final = np.where(inside, final, 0.0).astype(np.float32)
        full = float((layer.alpha * inside).sum())
        seen = float((a_vis * (1.0 - cover) * inside).sum())
        # a character thinner than a pixel never reaches alpha 0.5: box its faint pixels instead
        box = blend.box_of(final, layer.viewport) or blend.box_of(final, layer.viewport, FAINT_ALPHA)
        full_in = np.where(inside, layer.alpha, 0.0)
        full_box = blend.box_of(full_in, layer.viewport) or blend.box_of(full_in, layer.viewport, FAINT_ALPHA)
        vis = _keypoint_flags(layer, od, ovp, cover, W, H)
        drawn[i] = Drawn(layer.character_id, final, layer.viewport, box, full_box, vis,
                         float(np.clip(1.0 - seen / full, 0.0, 1.0)) if full > 0 else 1.0)
        nearer.append(i)
    return out, drawn  # type: ignore[return-value]


def _intersects(a, b) -> bool:
    return not (a[0] + a[2] <= b[0] or b[0] + b[2] <= a[0] or a[1] + a[3] <= b[1] or b[1] + b[3] <= a[1])


def _keypoint_flags(layer: Layer, od, ovp, cover, W: int, H: int) -> np.ndarray:
    """COCO flags after occlusion: visible keypoints behind scene geometry or a nearer
    character become 1 (in the image, occluded); outside the image 0."""
    vis = np.asarray(layer.kpt_vis, np.int64).copy()
    xy = np.asarray(layer.kpt_xy_px, float)
    for k in range(17):
        x, y = xy[k]
        if not (np.isfinite(x) and np.isfinite(y) and 0 <= x < W and 0 <= y < H):
            vis[k] = 0
            continue
        if vis[k] != 2:
            continue
        if od is not None:
            ix, iy = int(x) - ovp[0], int(y) - ovp[1]
            if 0 <= iy < od.shape[0] and 0 <= ix < od.shape[1] and od[iy, ix] + DEPTH_TOLERANCE_M < layer.kpt_depth_m[k]:
                vis[k] = 1
                continue
        lx, ly = int(x) - layer.viewport[0], int(y) - layer.viewport[1]
        if 0 <= ly < cover.shape[0] and 0 <= lx < cover.shape[1] and cover[ly, lx] > 0.5:
            vis[k] = 1
    return vis
