"""``SceneFootage``: a drone clip with its camera, per-frame poses and ground map, for
procedural (rendered and cached) and user scenes alike."""

from __future__ import annotations

import json
import logging
import os
from functools import cached_property
from pathlib import Path
from typing import Iterator

import numpy as np

from rangebench import camera
from rangebench.env import PROJECT_ROOT
from rangebench.errors import RangebenchError
from rangebench.render import MeshItem
from rangebench.runfolder import read_camera
from rangebench.scenes import world as W
from rangebench.scenes.config import SceneConfig
from rangebench.types import CameraModel, CameraPose

log = logging.getLogger(__name__)


def footage_root() -> Path:
    """Where rendered footage is cached (``RANGEBENCH_FOOTAGE`` overrides ``footage/``)."""
    return Path(os.environ.get("RANGEBENCH_FOOTAGE") or PROJECT_ROOT / "footage")


class SceneFootage:
    """Footage of one scene. Attributes: ``name``, ``folder``, ``clip_path``,
    ``tlog_path`` (None when the telemetry is an SRT), ``camera``, ``fps``,
    ``n_frames``, ``sequence_length``, ``n_sequences``, ``geo_ref``, ``poses`` (one
    ``CameraPose`` per frame, read back from the telemetry), ``ground_classes``
    (id -> name), ``allowed_classes``, ``sun_direction_world`` (3,) (the direction the
    light travels), ``rendered_now`` (True when this open rendered the footage)."""

    kind = "abstract"

    name: str
    folder: Path
    clip_path: Path
    tlog_path: Path | None
    camera: CameraModel
    fps: float
    n_frames: int
    sequence_length: int
    n_sequences: int
    geo_ref: camera.GeoReference
    poses: list[CameraPose]
    ground_classes: dict[int, str]
    allowed_classes: tuple[str, ...]
    sun_direction_world: np.ndarray
    rendered_now: bool = False
    config: SceneConfig

    # -- shared -----------------------------------------------------------------

    def _check_frame(self, frame: int) -> int:
        if not 0 <= int(frame) < self.n_frames:
            raise RangebenchError(f"{self.name}: frame {frame} out of range [0, {self.n_frames})")
        return int(frame)

    @cached_property
    def allowed_ids(self) -> np.ndarray:
        return np.array(sorted(k for k, v in self.ground_classes.items() if v in self.allowed_classes), np.int64)

    def frames(self, start: int = 0, stop: int | None = None, stride: int = 1) -> Iterator[tuple[int, np.ndarray]]:
        """Decoded ``(index, rgb (H, W, 3) uint8)`` of ``clip_path`` in ``range(start, stop, stride)``."""
        from rangebench.video import iter_frames

        return iter_frames(self.clip_path, start, self.n_frames if stop is None else min(stop, self.n_frames), stride)

    def grid_uv(self, downscale: int) -> np.ndarray:
        """Pixel centres (h*w, 2) of the ``downscale`` grid used by ``allowed_mask``:
        cell (r, c) is centred at ((c + 0.5) d, (r + 0.5) d)."""
        d = int(downscale)
        h, w = self.camera.height_px // d, self.camera.width_px // d
        vv, uu = np.mgrid[0:h, 0:w]
        return np.stack([(uu.ravel() + 0.5) * d, (vv.ravel() + 0.5) * d], axis=1).astype(float)

    def allowed_mask(self, frame: int, downscale: int = 8) -> np.ndarray:
        """(H // d, W // d) bool: the surface seen at the cell centre is of an allowed class,
        not hidden by an object and not an object's footprint."""
        d = int(downscale)
        h, w = self.camera.height_px // d, self.camera.width_px // d
        pts, ids = self.surface_points(frame, self.grid_uv(d))
        ok = np.isin(ids, self.allowed_ids) & self._free(pts, ids)
        return ok.reshape(h, w)

    def _free(self, pts: np.ndarray, ids: np.ndarray) -> np.ndarray:
        return np.ones(len(ids), bool)

    def sequences(self) -> list[tuple[int, int]]:
        """``[(frame_start, frame_stop), ...]`` of the non-overlapping sequences."""
        L = self.sequence_length
        return [(k * L, (k + 1) * L) for k in range(self.n_sequences)]

    def info(self) -> dict:
        return {"name": self.name, "kind": self.kind, "folder": str(self.folder), "clip": str(self.clip_path),
                "tlog": None if self.tlog_path is None else str(self.tlog_path),
                "size": [self.camera.width_px, self.camera.height_px], "fps": self.fps, "n_frames": self.n_frames,
                "sequence_length": self.sequence_length, "n_sequences": self.n_sequences,
                "hfov_deg": self.camera.hfov_deg, "rendered_now": self.rendered_now,
                "altitude_m": [float(min(p.position_m[2] for p in self.poses)),
                               float(max(p.position_m[2] for p in self.poses))],
                **({"telemetry": self.telemetry_record} if getattr(self, "telemetry_record", None) else {})}

    # -- per kind -----------------------------------------------------------------

    def surface_points(self, frame: int, uv_px) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def ground_class_at_world(self, xy_m) -> np.ndarray:
        raise NotImplementedError

    def occluder_meshes(self) -> list[MeshItem]:
        return []

    def occluder_depth(self, frame: int, viewport) -> np.ndarray:
        x0, y0, w, h = (int(v) for v in viewport)
        return np.full((h, w), np.inf, np.float32)

    def depth_map(self, frame: int, downscale: int = 8) -> np.ndarray:
        """(H // d, W // d) float32 depth along the optical axis of the first surface
        (ground or object) at the ``allowed_mask`` cell centres; inf for the sky."""
        frame = self._check_frame(frame)
        d_ = int(downscale)
        h, w = self.camera.height_px // d_, self.camera.width_px // d_
        uv = self.grid_uv(d_)
        pose = self.poses[frame]
        rays = camera.pixel_rays(self.camera, pose, uv)
        t = self._first_surface_t(frame, pose, rays, uv)
        return (t * (rays @ pose.R_world_from_cam[:, 2])).reshape(h, w).astype(np.float32)

    def _first_surface_t(self, frame, pose, rays, uv) -> np.ndarray:
        z0 = getattr(self, "ground_z_m", 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(rays[:, 2] < -1e-12, (z0 - pose.position_m[2]) / rays[:, 2], np.inf)

    def color_stats(self) -> dict:
        raise NotImplementedError


class ProceduralFootage(SceneFootage):
    """Rendered footage of a procedural scene (``footage/<name>/<key>/``)."""

    kind = "procedural"

    def __init__(self, cfg: SceneConfig, folder: Path, rendered_now: bool = False):
        from rangebench.telemetry import load_telemetry, poses_for_frames

        self.config = cfg
        self.folder = Path(folder)
        self.meta = json.loads((self.folder / "scene.json").read_text())
        self.name = cfg.name
        self.clip_path = self.folder / "clip.mp4"
        self.tlog_path = self.folder / "clip.tlog"
        self.camera = read_camera(self.folder / "camera.json")
        self.fps = float(self.meta["fps"])
        self.n_frames = int(self.meta["n_frames"])
        self.sequence_length = int(self.meta["sequence_length"])
        self.n_sequences = max(1, self.n_frames // self.sequence_length) if self.n_frames >= self.sequence_length else 1
        self.geo_ref = camera.GeoReference(cfg.geo.lat_deg, cfg.geo.lon_deg, cfg.geo.ground_alt_m)
        tl = load_telemetry(self.tlog_path)
        self.poses = poses_for_frames(tl, self.n_frames, self.fps, self.geo_ref)
        self.ground_classes = {int(k): v for k, v in self.meta["ground_classes"].items()}
        self.allowed_classes = tuple(self.meta["allowed_classes"])
        self.sun_direction_world = np.asarray(self.meta["sun_direction_world"], float)
        self.markers = self.meta.get("markers", [])
        self.rendered_now = rendered_now

    @cached_property
    def world(self) -> W.World:
        """The world's label raster and objects (textures are not loaded)."""
        with np.load(self.folder / "world.npz") as z:
            classes = z["classes"]
            extent, texel = float(z["extent_m"]), float(z["texel_m"])
        prims = [W.Primitive.from_dict(d) for d in self.meta["primitives"]]
        return W.World(self.meta["world"], extent, texel, classes, prims, self.sun_direction_world)

    def _rays(self, frame: int, uv_px):
        frame = self._check_frame(frame)
        uv = np.atleast_2d(np.asarray(uv_px, float))
        pose = self.poses[frame]
        return pose, uv, camera.pixel_rays(self.camera, pose, uv)

    def surface_points(self, frame: int, uv_px) -> tuple[np.ndarray, np.ndarray]:
        """World points (n, 3) where pixel rays (``uv_px`` (n, 2), pixel centres at +0.5)
        first meet a standable surface (ground z = 0 or a flat roof) and their class ids
        (n,); -1 and NaN where the ray meets the sky, a canopy, a trunk, a bench or a wall."""
        pose, uv, d = self._rays(frame, uv_px)
        o = pose.position_m
        t_obj, idx, top = self.world.first_object_hit(self.camera, pose, d, uv)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_g = np.where(d[:, 2] < -1e-12, -o[2] / d[:, 2], np.inf)
        ground = np.isfinite(t_g) & (t_g <= t_obj)
        pts = np.full((len(d), 3), np.nan)
        ids = np.full(len(d), -1, np.int64)
        if ground.any():
            p = o + d[ground] * t_g[ground, None]
            p[:, 2] = 0.0
            pts[ground] = p
            ids[ground] = self.world.class_at(p)
        prims = self.world.primitives
        roof = ~ground & np.isfinite(t_obj) & top
        if roof.any():
            ok = np.array([prims[k].standable_top for k in idx[roof]], bool)
            r = np.flatnonzero(roof)[ok]
            pts[r] = o + d[r] * t_obj[r, None]
            ids[r] = W.CLASS_ID["roof"]
        pts[ids < 0] = np.nan
        return pts, ids

    def _free(self, pts, ids):
        free = np.ones(len(ids), bool)
        g = (ids >= 0) & (ids != W.CLASS_ID["roof"])
        if g.any():
            _, blocked = self.world.class_and_blocked_at(pts[g])
            free[np.flatnonzero(g)[blocked]] = False
        return free

    def ground_class_at_world(self, xy_m) -> np.ndarray:
        """Ground class ids (n,) at world points (n, 2|3) (the ground raster: a roof point
        gives the class under the building, ``building``); -1 outside the world."""
        return self.world.class_at(xy_m)

    def occluder_meshes(self) -> list[MeshItem]:
        """World-space meshes of everything that can hide a person (canopies, trunks,
        benches, the building), sRGB vertex colours."""
        return self.world.meshes()

    def occluder_depth(self, frame: int, viewport) -> np.ndarray:
        """(h, w) float32 depth along the optical axis of the scene objects in the pixel
        rectangle ``viewport`` = (x0, y0, w, h) of frame ``frame``; inf where none. Exact
        ray casting of the same analytic shapes the meshes tessellate."""
        x0, y0, w, h = (int(v) for v in viewport)
        vv, uu = np.mgrid[y0:y0 + h, x0:x0 + w]
        uv = np.stack([uu.ravel() + 0.5, vv.ravel() + 0.5], axis=1).astype(float)
        pose, uv, d = self._rays(frame, uv)
        t, _, _ = self.world.first_object_hit(self.camera, pose, d, uv)
        depth = t * (d @ pose.R_world_from_cam[:, 2])
        return depth.reshape(h, w).astype(np.float32)

    def _first_surface_t(self, frame, pose, rays, uv) -> np.ndarray:
        t_g = super()._first_surface_t(frame, pose, rays, uv)
        t_o, _, _ = self.world.first_object_hit(self.camera, pose, rays, uv)
        return np.minimum(t_g, t_o)

    def color_stats(self) -> dict:
        """Colour statistics and sensor settings of the rendered clip (``mean_rgb``,
        ``std_rgb``, ``noise_sigma_dn``, ``blur_sigma_px``, motion blur, vignette, haze,
        shadow factor, light intensity/ambient used for objects)."""
        return dict(self.meta["color_stats"])
