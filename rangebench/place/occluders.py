"""Depth of the scene's occluding geometry in a small viewport, fast enough per character
per frame: the scene's occluder meshes are cut into spatial chunks once, and a viewport
renders only the chunks whose bounds project into it in front of the character.

The scene's own ``occluder_depth`` (exact ray casting) is the reference and the fallback
for scenes without meshes; this module rasterises the same tessellated shapes.
"""

from __future__ import annotations

import numpy as np

from rangebench.render import MeshItem, Renderer
from rangebench.types import CameraModel, CameraPose

CHUNK_M = 12.0
TILE_PX = 256  # one render-target size: prepared meshes are bound to one GL context


class OccluderDepth:
    """``depth(cam, pose, viewport, max_depth_m) -> (h, w) float32`` (inf where nothing)."""

    def __init__(self, meshes: list[MeshItem], chunk_m: float = CHUNK_M):
        self._renderer = Renderer()
        self._parts: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []  # vertices, faces, colours
        for m in meshes:
            v = np.asarray(m.vertices_m, float)
            f = np.asarray(m.faces, np.int64)
            if not len(f):
                continue
            cell = np.floor(v[f].mean(axis=1)[:, :2] / chunk_m).astype(np.int64)
            key = cell[:, 0] * 1_000_003 + cell[:, 1]
            order = np.argsort(key, kind="stable")
            bounds = np.flatnonzero(np.diff(key[order])) + 1
            for sel in np.split(order, bounds):
                used, inv = np.unique(f[sel], return_inverse=True)
                vc = None if m.vertex_colors is None else np.asarray(m.vertex_colors)[used]
                self._parts.append((v[used], inv.reshape(-1, 3), vc))
        lo = np.array([p[0].min(axis=0) for p in self._parts]).reshape(-1, 3)
        hi = np.array([p[0].max(axis=0) for p in self._parts]).reshape(-1, 3)
        # (n, 8, 3) bounding-box corners of every chunk, for one vectorised culling test
        sel = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        both = np.stack([lo, hi], axis=1)  # (n, 2, 3)
        self._corners = np.stack([both[:, sel[:, d], d] for d in range(3)], axis=2) if len(lo) else np.zeros((0, 8, 3))

    @property
    def n_chunks(self) -> int:
        return len(self._parts)

    def relevant(self, cam: CameraModel, pose: CameraPose, viewport, max_depth_m: float = np.inf) -> np.ndarray:
        """Indices of the chunks that may cover part of ``viewport`` nearer than ``max_depth_m``."""
        if not len(self._corners):
            return np.zeros(0, np.int64)
        x0, y0, w, h = viewport
        pc = pose.world_to_cam(self._corners.reshape(-1, 3)).reshape(-1, 8, 3)
        z = pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cam.fx * pc[..., 0] / z + cam.cx
            v = cam.fy * pc[..., 1] / z + cam.cy
        straddle = (z <= 0.05).any(axis=1) & (z > 0.05).any(axis=1)
        front = (z > 0.05).all(axis=1)
        overlap = ~((u.max(axis=1) < x0) | (u.min(axis=1) > x0 + w) | (v.max(axis=1) < y0) | (v.min(axis=1) > y0 + h))
        near = z.min(axis=1) < max_depth_m
        keep = near & front & overlap
        # a chunk across the camera plane has no bounded projection: test its vertices in front
        for i in np.flatnonzero(near & straddle):
            q = pose.world_to_cam(self._parts[i][0])
            q = q[q[:, 2] > 0.05]
            if not len(q):
                continue
            qu, qv = cam.fx * q[:, 0] / q[:, 2] + cam.cx, cam.fy * q[:, 1] / q[:, 2] + cam.cy
            keep[i] = not (qu.max() < x0 or qu.min() > x0 + w or qv.max() < y0 or qv.min() > y0 + h)
        return np.flatnonzero(keep)

    def depth(self, cam: CameraModel, pose: CameraPose, viewport, max_depth_m: float = np.inf) -> np.ndarray:
        x0, y0, w, h = (int(v) for v in viewport)
        out = np.full((h, w), np.inf, np.float32)
        idx = self.relevant(cam, pose, (x0, y0, w, h), max_depth_m)
        if not len(idx):
            return out
        vs, fs, off = [], [], 0
        for i in idx:
            v, f, _ = self._parts[i]
            vs.append(v)
            fs.append(f + off)
            off += len(v)
        mesh = Renderer.prepare([MeshItem(np.concatenate(vs), np.concatenate(fs), smooth=False)])
        for ty in range(0, h, TILE_PX):
            for tx in range(0, w, TILE_PX):
                r = self._renderer.render([], cam, pose, viewport=(x0 + tx, y0 + ty, TILE_PX, TILE_PX), prepared=mesh)
                hh, ww = min(TILE_PX, h - ty), min(TILE_PX, w - tx)
                out[ty:ty + hh, tx:tx + ww] = r.depth_m[:hh, :ww]
        return out

    def close(self) -> None:
        self._renderer.close()
