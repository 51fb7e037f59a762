"""Render a posed character into a drone camera view: a tight viewport around it only.

``render_character`` places the character at a ground anchor with a heading, projects
its mesh to find the pixel box it covers, renders just that box (principal-point
shift, see ``rangebench.render``) and returns the COCO keypoints in pixels with
visibility flags from a depth test against the rendered depth.

Rendering is pinhole: a camera's lens distortion is ignored here (keypoints are
projected with the same pinhole model, so pixels and keypoints agree).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rangebench.bodies.base import PosedSequence
from rangebench.camera import project, rot_z
from rangebench.render import Light, Renderer, RenderResult, mesh_from_arrays
from rangebench.types import CameraModel, CameraPose

# How far (m) a keypoint may sit behind the rendered surface at its pixel and still
# count as visible: keypoints are joints inside the body, deeper for the trunk.
# Order: nose, eyes, ears, shoulders, elbows, wrists, hips, knees, ankles.
KPT_DEPTH_TOL_M = np.array([0.05, 0.05, 0.05, 0.09, 0.09, 0.12, 0.12, 0.08, 0.08, 0.07, 0.07,
                            0.14, 0.14, 0.09, 0.09, 0.10, 0.10])


def character_to_world(points_char: np.ndarray, anchor_world_m, yaw_rad: float) -> np.ndarray:
    """Character-frame points (n, 3) -> world: ``Rz(yaw) @ p + anchor`` (yaw 0 faces +y
    = north; positive yaw turns the character counter-clockwise, seen from above)."""
    return np.asarray(points_char, float) @ rot_z(yaw_rad).T + np.asarray(anchor_world_m, float)


def mesh_viewport(uv_px: np.ndarray, cam: CameraModel, margin_px: int = 4):
    """Integer viewport (x0, y0, w, h) covering projected points (n, 2) plus a margin,
    clipped to the image; None when it does not overlap the image."""
    lo = np.floor(np.nanmin(uv_px, axis=0)) - margin_px
    hi = np.ceil(np.nanmax(uv_px, axis=0)) + margin_px
    x0, y0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
    x1, y1 = min(int(hi[0]), cam.width_px), min(int(hi[1]), cam.height_px)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1 - x0, y1 - y0


def keypoint_visibility(kpt_uv_px: np.ndarray, kpt_depth_m: np.ndarray, in_image: np.ndarray,
                        result: RenderResult, tol_m: np.ndarray = KPT_DEPTH_TOL_M) -> np.ndarray:
    """COCO flags (17,): 0 outside the image, 1 inside but behind other geometry (the
    rendered depth at its pixel is nearer by more than ``tol_m``), 2 visible."""
    vis = np.zeros(len(kpt_uv_px), np.int64)
    x0, y0, w, h = result.viewport
    for k in np.flatnonzero(in_image):
        u, v = int(np.floor(kpt_uv_px[k, 0])) - x0, int(np.floor(kpt_uv_px[k, 1])) - y0
        if not (0 <= u < w and 0 <= v < h):
            vis[k] = 2  # outside the drawn box: nothing of the character covers it
            continue
        surf = float(result.depth_m[v, u])
        if not np.isfinite(surf):
            # a joint just off the silhouette edge (thin limb, coarse raster): the nearest
            # surface around it decides
            d = result.depth_m[max(v - 1, 0):v + 2, max(u - 1, 0):u + 2]
            surf = float(d.min())
        vis[k] = 2 if not np.isfinite(surf) or kpt_depth_m[k] <= surf + tol_m[k] else 1
    return vis


def _bucket(n: int) -> int:
    """Render-target size for a viewport side: multiples of 32 px (64 px above 512), so
    a moving character reuses a few GL framebuffers instead of reallocating every frame."""
    step = 32 if n <= 512 else 64
    return -(-n // step) * step


def depth_range(depth_m: np.ndarray) -> tuple[float, float]:
    """Near/far clip planes (m) hugging a character whose vertices lie at optical-axis
    depths ``depth_m`` (n,): depth-buffer precision goes with near/far, so a tight range
    keeps touching parts (a doll's joint balls in its limbs) from z-fighting."""
    d = np.asarray(depth_m, float)
    d = d[d > 0]
    return max(0.05, 0.5 * float(d.min())), 2.0 * float(d.max()) + 1.0


def _render_bucketed(renderer: Renderer, mesh, cam: CameraModel, pose: CameraPose, vp, light,
                     near_far=(0.05, 5000.0)) -> RenderResult:
    """Render ``vp`` = (x0, y0, w, h) through a bucket-sized target and crop back to it
    (the principal-point shift makes the extra rows/columns simply more of the image)."""
    x0, y0, w, h = vp
    bw, bh = _bucket(w), _bucket(h)
    r = renderer.render([], cam, pose, viewport=(x0, y0, bw, bh), light=light, prepared=[mesh],
                        znear_m=near_far[0], zfar_m=near_far[1])
    if (bw, bh) == (w, h):
        return r
    return RenderResult(np.ascontiguousarray(r.rgba[:h, :w]), np.ascontiguousarray(r.depth_m[:h, :w]), (x0, y0, w, h))


def render_character(renderer: Renderer, posed: PosedSequence, t: int, anchor_world_m, yaw_rad: float,
                     cam: CameraModel, pose: CameraPose, light: Light | None = None, margin_px: int = 4):
    """Render frame ``t`` of a posed character standing at ``anchor_world_m`` (its feet
    on the ground there) with heading ``yaw_rad``.

    Returns ``(RenderResult, keypoints_px (17, 2), kpt_vis (17,), kpt_world (17, 3))``,
    the render covering only the character's pixel box (+ ``margin_px``) clipped to the
    image, or None when the character is entirely outside the image or behind the camera.
    A sequence with a ``coarse`` mesh is drawn with it when the character is small.
    """
    pin = replace(cam, distortion=()) if cam.distortion else cam
    kw = character_to_world(posed.keypoints_3d(t), anchor_world_m, yaw_rad)
    pk = project(pin, pose, kw)
    drawn = posed
    if posed.coarse is not None and pk.in_front.all():
        # keypoints span ankle..eyes; the whole body is ~15% taller
        if 1.15 * np.ptp(pk.uv_px[:, 1]) < posed.coarse_below_px:
            drawn = posed.coarse
    v_world = character_to_world(drawn.vertices(t), anchor_world_m, yaw_rad)
    pv = project(pin, pose, v_world)
    if not pv.in_front.all():
        if not pv.in_front.any():
            return None
        # part behind the camera: the projected box is unbounded, render the whole image
        vp = (0, 0, pin.width_px, pin.height_px)
    else:
        vp = mesh_viewport(pv.uv_px, pin, margin_px)
        if vp is None:
            return None
    mesh = mesh_from_arrays(v_world, drawn.faces, drawn.vertex_colors)
    res = _render_bucketed(renderer, mesh, pin, pose, vp, light, depth_range(pv.depth_m))
    if not np.any(res.rgba[..., 3] > 0):
        return None
    vis = keypoint_visibility(pk.uv_px, pk.depth_m, pk.in_image, res)
    return res, pk.uv_px, vis, kw
