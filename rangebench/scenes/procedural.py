"""Render procedural drone footage: flight -> telemetry -> per-frame ground ray cast
(perspective warps of mip-mapped world textures) + pyrender objects -> sensor model ->
H.264 clip, MAVLink tlog, camera.json, world.npz and scene.json.

Pixel convention (shared with pyrender and ``rangebench.camera`` with cx = W/2): pixel
index (i, j) covers [i, i+1) x [j, j+1) in ``uv_px`` and its centre is (i+0.5, j+0.5).
"""

from __future__ import annotations

import json
import logging
import shutil
import threading
import time
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from rangebench import camera
from rangebench import progress as reporting
from rangebench.runfolder import write_camera, write_poses
from rangebench.runio import atomic_path, write_json_atomic
from rangebench.scenes import world as W
from rangebench.types import CameraModel, CameraPose, TelemetrySample
from rangebench.video import ENCODER_ID

log = logging.getLogger(__name__)

RENDERER_VERSION = 4  # bump when the look or the geometry of rendered footage changes (new cache key)
HAZE_M = 2500.0  # extinction length of the atmosphere
SKY_HORIZON = np.array([204, 214, 224], np.float32)
SKY_ZENITH = np.array([96, 140, 198], np.float32)
BAND_ROWS = 32
RENDER_UNIT_FRAMES = 20  # frames per unit of a sharded render (~30 s of work at 4K, 0.5 GB raw)
KEEP_MARGIN_BYTES = 2 * 1024**3  # free disk left over when a render keeps its raw frames for resuming
DETAIL_MAX_LEVEL = 7  # detail mip level (64 cm texels) beyond which it is averaged out


# ----------------------------------------------------------------------------- flight

def flight_samples(cfg, n_frames: int, ref: camera.GeoReference) -> list[TelemetrySample]:
    """Telemetry samples (quantised exactly as a tlog stores them) of every frame of the
    configured flight. Frame ``i`` is at ``t_s = i / fps``."""
    from rangebench.telemetry import quantize_sample

    fl = cfg.procedural.flight
    rng = np.random.default_rng(cfg.procedural.seed + 17)
    t = np.arange(n_frames) / cfg.fps
    phase = (1 - np.cos(2 * np.pi * t / fl.cycle_s)) / 2  # 0 at t = 0, 1 at half a cycle
    alt = fl.altitude_m[0] + (fl.altitude_m[1] - fl.altitude_m[0]) * phase
    pitch = fl.gimbal_pitch_deg[0] + (fl.gimbal_pitch_deg[1] - fl.gimbal_pitch_deg[0]) * phase
    hd = np.radians(fl.heading_deg)
    fwd = np.array([np.sin(hd), np.cos(hd)])
    if fl.pattern == "orbit":
        c = np.asarray(fl.orbit_center_xy_m)
        a0 = np.arctan2(fl.start_xy_m[1] - c[1], fl.start_xy_m[0] - c[0])
        ang = a0 + fl.speed_mps * t / fl.orbit_radius_m
        xy = c + fl.orbit_radius_m * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        to_c = c - xy
        heading = np.arctan2(to_c[:, 0], to_c[:, 1])  # look at the centre (compass angle)
    else:
        xy = np.asarray(fl.start_xy_m) + t[:, None] * fl.speed_mps * fwd
        heading = np.full(n_frames, hd)
    # Wind: slow position wander and a little attitude jitter the gimbal does not remove.
    wander = np.stack([np.sin(2 * np.pi * t / p + rng.uniform(0, 6)) for p in (7.3, 9.1, 5.7)], axis=1)
    xy = xy + 0.15 * wander[:, :2]
    alt = alt + 0.08 * wander[:, 2]
    yaw = heading + np.radians(fl.yaw_sweep_deg) * np.sin(2 * np.pi * t / fl.yaw_period_s)
    yaw = yaw + np.radians(0.05) * np.sin(2 * np.pi * t / 1.3 + rng.uniform(0, 6))
    pitch = pitch + 0.05 * np.sin(2 * np.pi * t / 1.7 + rng.uniform(0, 6))
    roll = np.radians(0.04) * np.sin(2 * np.pi * t / 2.3 + rng.uniform(0, 6))
    out = []
    for i in range(n_frames):
        R = camera.camera_R_from_angles(float(roll[i]), float(np.radians(pitch[i])), float(yaw[i]))
        lat, lon, _ = camera.enu_to_geodetic(np.array([xy[i, 0], xy[i, 1], 0.0]), ref.lat_deg, ref.lon_deg, 0.0)
        s = TelemetrySample(
            t_s=float(t[i]), lat_deg=float(lat), lon_deg=float(lon), rel_alt_m=float(alt[i]),
            roll_rad=0.0, pitch_rad=float(np.radians(-1.5 * fl.speed_mps)), yaw_rad=float(np.mod(yaw[i], 2 * np.pi)),
            gimbal_q_wxyz=tuple(camera.gimbal_quaternion_from_camera_R(R)), gimbal_yaw_in_earth_frame=True)
        out.append(quantize_sample(s))
    return out


# ----------------------------------------------------------------------------- ground

def _warp(src, M, w, h, interp, border):
    return cv2.warpPerspective(src, M, (w, h), flags=interp | cv2.WARP_INVERSE_MAP, borderMode=border)


class GroundRenderer:
    """Ray-casts the ground plane and sky for one camera, frame after frame."""

    CLOUD_M = 1500.0  # cloud layer height
    CLOUD_TEXEL_M = 40.0

    def __init__(self, world: W.World, cam: CameraModel, seed: int = 0):
        self.world, self.cam = world, cam
        self.Kinv = np.linalg.inv(cam.K)
        n = W._fft_noise(np.random.default_rng(seed), 512, beta=2.2, fmin=1 / 256)
        self.clouds = np.clip((n - 0.4) * 0.6, 0, 0.8).astype(np.float32)
        self.ch_lut, amp = W.detail_lookup()
        self.amp_lut = amp
        self.n_alb = len(world.albedo)
        self.n_det = len(world.detail)

    def _tex_matrix(self, level: int, texel_m: float, x0: float, ytop: float) -> np.ndarray:
        tl = texel_m * 2 ** level
        return np.array([[1 / tl, 0, -x0 / tl - 0.5], [0, -1 / tl, ytop / tl - 0.5], [0, 0, 1.0]])

    def render(self, pose: CameraPose) -> np.ndarray:
        """(H, W, 3) uint8 ground + sky as seen from ``pose``."""
        cam, wd = self.cam, self.world
        Wp, Hp = cam.width_px, cam.height_px
        o = pose.position_m
        Rcw = pose.R_cam_from_world
        Hm = cam.K @ Rcw @ np.array([[1, 0, -o[0]], [0, 1, -o[1]], [0, 0, -o[2]]])
        Hinv = np.linalg.inv(Hm)
        # dz (world up component of the unnormalised ray) is linear in (u, v).
        gz = pose.R_world_from_cam[2] @ self.Kinv  # dz = gz . (u, v, 1)
        out = np.empty((Hp, Wp, 3), np.uint8)
        rows = np.arange(Hp) + 0.5
        fp = self._row_footprints(Hinv, rows, gz)
        P = W.DETAIL_SIZE * W.DETAIL_TEXEL_M
        xs, ys = np.floor(o[0] / P) * P, np.floor(o[1] / P) * P
        lvl_a = np.log2(np.maximum(fp / wd.texel_m, 1.0))
        lvl_d = np.log2(np.maximum(fp / W.DETAIL_TEXEL_M, 1.0))
        amp_lut = self.amp_lut
        for y0 in range(0, Hp, BAND_ROWS):
            y1 = min(Hp, y0 + BAND_ROWS)
            h = y1 - y0
            vmax = y1 - 0.5
            dz_lo = min(gz @ [0.5, y0 + 0.5, 1], gz @ [Wp - 0.5, y0 + 0.5, 1],
                        gz @ [0.5, vmax, 1], gz @ [Wp - 0.5, vmax, 1])
            if dz_lo >= 0:  # whole band above the horizon
                out[y0:y1] = self._sky(pose, y0, y1)
                continue
            B = np.array([[1, 0, 0.5], [0, 1, y0 + 0.5], [0, 0, 1.0]])
            G = Hinv @ B
            c = min(y1 - 1, (y0 + y1) // 2)
            la = float(min(lvl_a[c] if np.isfinite(lvl_a[c]) else 99, self.n_alb - 1))
            ld = float(min(lvl_d[c] if np.isfinite(lvl_d[c]) else 99, self.n_det - 1))
            alb = self._trilinear(wd.albedo, la, G, wd.texel_m, wd.x0_m, wd.ytop_m, Wp, h, cv2.BORDER_REFLECT)
            if ld < DETAIL_MAX_LEVEL:
                # Detail is noise-like: the nearest mip level per band is enough (no visible seams).
                lv = int(round(ld))
                det = _warp(wd.detail[lv], self._tex_matrix(lv, W.DETAIL_TEXEL_M, xs, ys) @ G, Wp, h,
                            cv2.INTER_LINEAR, cv2.BORDER_WRAP)
                M0 = self._tex_matrix(0, wd.texel_m, wd.x0_m, wd.ytop_m) @ G
                cls = _warp(wd.classes, M0, Wp, h, cv2.INTER_NEAREST, cv2.BORDER_REPLICATE) & (W.BLOCKED_BIT - 1)
                d = np.take_along_axis(det, self.ch_lut[cls][..., None], axis=2)[..., 0]
                # gain as uint8 with 128 = 1.0 so the multiply runs in OpenCV's saturating uint8 path
                fade = max(0.0, 1.0 - ld / DETAIL_MAX_LEVEL) ** 0.5
                gain = (128 + (amp_lut * fade)[cls] * (d.astype(np.float32) - 128)).clip(0, 255).astype(np.uint8)
                band = cv2.multiply(alb, cv2.merge([gain, gain, gain]), scale=1 / 128)
            else:
                band = alb
            dz_hi = max(gz @ [0.5, y0 + 0.5, 1], gz @ [Wp - 0.5, y0 + 0.5, 1],
                        gz @ [0.5, vmax, 1], gz @ [Wp - 0.5, vmax, 1])
            t_far = -o[2] / dz_hi * np.linalg.norm(self.Kinv @ [Wp / 2, (y0 + y1) / 2, 1]) if dz_hi < 0 else np.inf
            if t_far > 0.03 * HAZE_M:
                band = self._haze_and_sky(pose, band, y0, y1, gz)
            out[y0:y1] = band
        return out

    def draw_markers(self, img: np.ndarray, pose: CameraPose, markers) -> None:
        """Paint calibration discs by exact ray casting (4x4 supersampled coverage), so
        their image is sharp and exactly where the ground geometry puts it."""
        cam = self.cam
        for m in markers:
            c = np.array([m.xy_m[0], m.xy_m[1], 0.0])
            a = np.linspace(0, 2 * np.pi, 16, endpoint=False)
            ring = c + m.radius_m * np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
            pr = camera.project(cam, pose, ring)
            if not pr.in_front.all():
                continue
            u0, v0 = np.floor(pr.uv_px.min(axis=0)).astype(int) - 1
            u1, v1 = np.ceil(pr.uv_px.max(axis=0)).astype(int) + 1
            u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, cam.width_px), min(v1, cam.height_px)
            if u1 <= u0 or v1 <= v0:
                continue
            ss = 4
            off = (np.arange(ss) + 0.5) / ss
            uu = (np.arange(u0, u1)[:, None] + off[None]).ravel()
            vv = (np.arange(v0, v1)[:, None] + off[None]).ravel()
            U, V = np.meshgrid(uu, vv)
            hit = camera.pixel_to_ground(cam, pose, np.stack([U.ravel(), V.ravel()], axis=1))
            inside = (np.hypot(hit.point_m[:, 0] - c[0], hit.point_m[:, 1] - c[1]) <= m.radius_m) & hit.hit
            cov = inside.reshape(v1 - v0, ss, u1 - u0, ss).mean(axis=(1, 3))[..., None]
            patch = img[v0:v1, u0:u1].astype(np.float32)
            img[v0:v1, u0:u1] = (patch * (1 - cov) + np.asarray(m.rgb, np.float32) * cov).round().astype(np.uint8)

    def _trilinear(self, pyr, level, G, texel_m, x0, ytop, w, h, border):
        l0 = int(np.floor(level))
        f = level - l0
        a = _warp(pyr[l0], self._tex_matrix(l0, texel_m, x0, ytop) @ G, w, h, cv2.INTER_LINEAR, border)
        if f < 0.02 or l0 + 1 >= len(pyr):
            return a
        b = _warp(pyr[l0 + 1], self._tex_matrix(l0 + 1, texel_m, x0, ytop) @ G, w, h, cv2.INTER_LINEAR, border)
        return cv2.addWeighted(a, 1 - f, b, f, 0)

    def _row_footprints(self, Hinv, rows, gz) -> np.ndarray:
        """Ground metres per pixel (largest over the row's left, centre and right)."""
        Wp = self.cam.width_px
        best = np.zeros(len(rows))
        for u in (0.5, Wp / 2, Wp - 0.5):
            pts = []
            for du, dv in ((0, 0), (1, 0), (0, 1)):
                q = np.stack([np.full_like(rows, u + du), rows + dv, np.ones_like(rows)])
                g = Hinv @ q
                with np.errstate(divide="ignore", invalid="ignore"):
                    pts.append(g[:2] / g[2])
            dz = gz @ np.stack([np.full_like(rows, u), rows + 1, np.ones_like(rows)])
            fp = np.maximum(np.linalg.norm(pts[1] - pts[0], axis=0), np.linalg.norm(pts[2] - pts[0], axis=0))
            fp = np.where(dz < 0, fp, np.inf)
            best = np.maximum(best, fp)
        return best

    def _rays(self, pose, y0, y1):
        Wp = self.cam.width_px
        u = np.arange(Wp, dtype=np.float32) + 0.5
        v = np.arange(y0, y1, dtype=np.float32) + 0.5
        M = (pose.R_world_from_cam @ self.Kinv).astype(np.float32)
        d = [M[k, 0] * u[None, :] + (M[k, 1] * v[:, None] + M[k, 2]) for k in range(3)]
        n = np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        return d[0] / n, d[1] / n, d[2] / n

    def _sky_color(self, dx, dy, dz):
        """Sky gradient with a layer of fair-weather clouds (planar, ``CLOUD_M`` up)."""
        e = np.clip(dz, 0, 1)
        k = np.sqrt(e / 0.5).clip(0, 1)[..., None]
        sky = SKY_HORIZON * (1 - k) + SKY_ZENITH * k
        up = dz > 0.004
        if up.any():
            with np.errstate(divide="ignore", invalid="ignore"):
                s = self.CLOUD_M / np.where(up, dz, 1.0) / self.CLOUD_TEXEL_M
            mx = np.where(up, dx * s, 0).astype(np.float32)
            my = np.where(up, -dy * s, 0).astype(np.float32)
            c = cv2.remap(self.clouds, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            # Clouds thin out towards the horizon (haze) and far away (texture minification).
            c = (c * np.clip(dz / 0.15, 0, 1) * up)[..., None]
            sky = sky * (1 - c) + np.array([238, 240, 244], np.float32) * c
        return sky

    def _sky(self, pose, y0, y1):
        dx, dy, dz = self._rays(pose, y0, y1)
        return self._sky_color(dx, dy, dz).clip(0, 255).astype(np.uint8)

    def _haze_and_sky(self, pose, band, y0, y1, gz):
        dx, dy, dz = self._rays(pose, y0, y1)
        with np.errstate(divide="ignore"):
            t = np.where(dz < 0, -pose.position_m[2] / np.minimum(dz, -1e-9), np.inf)
        hz = (1 - np.exp(-t / HAZE_M))[..., None]
        sky = self._sky_color(dx, dy, dz)
        col = band.astype(np.float32) * (1 - hz) + SKY_HORIZON * hz
        col = np.where((dz >= 0)[..., None], sky, col)
        return col.clip(0, 255).astype(np.uint8)


# ----------------------------------------------------------------------------- sensor

class Sensor:
    """Lens blur, vignetting, linear motion blur and Gaussian read noise."""

    def __init__(self, sensor_cfg, cam: CameraModel, scale: float, rng: np.random.Generator):
        self.cfg = sensor_cfg
        self.blur_sigma_px = sensor_cfg.blur_sigma_px * scale
        self.noise_sigma_dn = sensor_cfg.noise_sigma_dn
        self.rng = rng
        # Read noise: one frame-sized bank (+ margin) cut at a random offset every frame;
        # split in positive and negative parts so adding it is two saturating uint8 ops.
        self.margin = 64
        H, Wd = cam.height_px + self.margin, cam.width_px + self.margin
        noise = np.round(rng.normal(0, self.noise_sigma_dn, (H, Wd, 3))).astype(np.int16) if self.noise_sigma_dn > 0 else None
        self.noise_pos = None if noise is None else np.clip(noise, 0, 255).astype(np.uint8)
        self.noise_neg = None if noise is None else np.clip(-noise, 0, 255).astype(np.uint8)
        yy, xx = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float32)
        r2 = ((xx + 0.5 - cam.cx) ** 2 + (yy + 0.5 - cam.cy) ** 2) / (cam.cx ** 2 + cam.cy ** 2)
        self.vignette_strength = 0.18
        g = 1 - self.vignette_strength * r2 ** 1.5
        self.vignette = cv2.merge([np.round(g * 128).astype(np.uint8)] * 3)
        self._rng_state0 = rng.bit_generator.state
        self._at_frame = 0

    def seek(self, frame: int) -> None:
        """Put the noise stream where it is before ``frame`` in a render from frame 0
        (two draws per frame), so a frame range renders the same pixels on any worker."""
        if frame == self._at_frame:
            return
        self.rng.bit_generator.state = self._rng_state0
        if self.noise_pos is not None:
            for _ in range(int(frame)):
                self.rng.integers(0, self.margin, 2)
        self._at_frame = int(frame)

    def kernel(self, flow_px: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Separable blur (kx, ky): the lens Gaussian convolved with a box along each axis
        of the frame's image motion (the axis-separable stand-in for a linear motion
        blur; a diagonal streak becomes a thin parallelogram)."""
        length = float(np.linalg.norm(flow_px) * self.cfg.shutter_fraction)
        g = np.array([1.0], np.float32)
        if self.blur_sigma_px >= 0.3:
            r = int(np.ceil(3 * self.blur_sigma_px))
            g = cv2.getGaussianKernel(2 * r + 1, self.blur_sigma_px).astype(np.float32).ravel()
        f = np.abs(np.asarray(flow_px, float)) * self.cfg.shutter_fraction
        kx = np.convolve(g, box_kernel_1d(f[0])).astype(np.float32)
        ky = np.convolve(g, box_kernel_1d(f[1])).astype(np.float32)
        return kx / kx.sum(), ky / ky.sum(), length

    def apply(self, img: np.ndarray, flow_px: np.ndarray) -> tuple[np.ndarray, float]:
        """Returns the sensor image and the motion blur length used (px)."""
        kx, ky, length = self.kernel(flow_px)
        if len(kx) > 1 or len(ky) > 1:
            img = cv2.sepFilter2D(img, -1, kx, ky, borderType=cv2.BORDER_REFLECT)
        img = cv2.multiply(img, self.vignette, scale=1 / 128)
        if self.noise_pos is not None:
            h, w = img.shape[:2]
            oy, ox = (int(v) for v in self.rng.integers(0, self.margin, 2))
            img = cv2.add(img, self.noise_pos[oy:oy + h, ox:ox + w])
            img = cv2.subtract(img, self.noise_neg[oy:oy + h, ox:ox + w])
        self._at_frame += 1
        return img, length


def box_kernel_1d(length_px: float) -> np.ndarray:
    """Normalised 1-D box of a fractional ``length_px`` (odd size, centred; [1] when < 0.5 px)."""
    if length_px < 0.5:
        return np.array([1.0])
    k = max(3, int(np.ceil(length_px + 1)) | 1)
    c = k // 2
    x = np.arange(k) - c
    # coverage of [x - 0.5, x + 0.5] by [-L/2, L/2]
    ker = np.clip(np.minimum(x + 0.5, length_px / 2) - np.maximum(x - 0.5, -length_px / 2), 0, None)
    return ker / ker.sum()


def image_flow_px(cam: CameraModel, a: CameraPose, b: CameraPose) -> np.ndarray:
    """Image motion (2,) px of the ground point seen at (W/2, 0.7 H) from pose a to b."""
    hit = camera.pixel_to_ground(cam, a, [[cam.width_px / 2, 0.7 * cam.height_px]])
    if not hit.hit[0]:
        return np.zeros(2)
    pb = camera.project(cam, b, hit.point_m)
    return np.nan_to_num(pb.uv_px[0] - [cam.width_px / 2, 0.7 * cam.height_px])


# ----------------------------------------------------------------------------- render

def render_scene(cfg, folder: Path, *, size: tuple[int, int] | None = None, n_frames: int | None = None,
                 progress: bool = True, workers=None, unit_dir: Path | None = None) -> dict:
    """Render a procedural scene into ``folder`` (clip.mp4, clip.tlog, camera.json,
    world.npz, scene.json last). Returns the scene.json content.

    With parallel ``workers`` (a ``rangebench.schedule.Workers``) frame ranges of
    ``RENDER_UNIT_FRAMES`` frames are rendered by the workers into raw frame files, which
    this process encodes in frame order with the same encoder as a serial render: the
    clip is byte-identical for any number of workers. ``unit_dir``: where those files
    are kept until the caller has the finished render (so a killed render resumes with
    the ranges it finished, on any workers, serial included); None: in ``folder``,
    deleted once encoded."""
    from rangebench.schedule import SERIAL

    workers = workers or SERIAL
    t_start = time.perf_counter()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    job = _RenderJob.get(cfg, size, n_frames)
    n, cam = job.n, job.cam
    if not workers.parallel:
        job.tiles, job.ground, job.sensor  # noqa: B018  (built before the loop's clock starts)
    bar = reporting.start(f"render {cfg.name} {cam.width_px}x{cam.height_px}", n, enabled=progress)
    t_loop = time.perf_counter()
    cpu_loop = time.process_time()
    try:
        if workers.parallel or finished_units(unit_dir):
            acc = _render_sharded(job, folder, workers, bar, unit_dir)
        else:
            acc = _render_serial(job, folder, bar)
    finally:
        bar.close()
        _RenderJob._cache.clear()  # the world is large; the footage reopens what it needs
    loop_s = time.perf_counter() - t_loop
    loop_cpu_s = time.process_time() - cpu_loop + acc.pop("worker_cpu_s", 0.0)
    _write_scene_files(job, folder)
    meta = _scene_meta(job, acc, loop_s, loop_cpu_s, time.perf_counter() - t_start, workers)
    write_json_atomic(folder / "scene.json", meta)
    log.info("rendered %s: %d frames at %dx%d, %.2f frames/s", cfg.name, n, cam.width_px, cam.height_px,
             n / loop_s if loop_s else 0)
    return meta


class _RenderJob:
    """Everything a render of one (config, size, frames) needs, built once per process
    (world generation takes seconds at 4K): poses, world, sensor, ground renderer."""

    _cache: dict = {}

    @classmethod
    def get(cls, cfg, size, n_frames) -> "_RenderJob":
        key = (cfg.model_dump_json(), None if size is None else tuple(size), n_frames)
        if key not in cls._cache:
            cls._cache.clear()  # one job per process at a time: a 4K world is large
            cls._cache[key] = cls(cfg, size, n_frames)
        return cls._cache[key]

    def __init__(self, cfg, size, n_frames):
        self.cfg = cfg
        pc = cfg.procedural
        self.cam_full = cfg.camera.model()
        self.cam = self.cam_full if size is None else self.cam_full.scaled(*size)
        self.n = int(n_frames or cfg.n_frames or cfg.sequence_length)
        self.ref = camera.GeoReference(cfg.geo.lat_deg, cfg.geo.lon_deg, cfg.geo.ground_alt_m)
        self.samples = flight_samples(cfg, self.n, self.ref)
        self.poses = [camera.pose_from_telemetry(s, self.ref) for s in self.samples]
        full_px = self.cam_full.width_px * self.cam_full.height_px
        self.bitrate = max(1e6, pc.sensor.bitrate_mbps * 1e6 * (self.cam.width_px * self.cam.height_px) / full_px)

    # built on first use: the process that only encodes a sharded render needs them at the end
    @cached_property
    def world(self) -> W.World:
        t0 = time.perf_counter()
        world = W.generate(self.cfg.procedural)
        self.t_world = time.perf_counter() - t0
        return world

    @cached_property
    def sensor(self) -> "Sensor":
        rng = np.random.default_rng(self.cfg.procedural.seed + 99)
        return Sensor(self.cfg.procedural.sensor, self.cam, self.cam.width_px / self.cam_full.width_px, rng)

    @cached_property
    def ground(self) -> GroundRenderer:
        return GroundRenderer(self.world, self.cam, seed=self.cfg.procedural.seed)

    @cached_property
    def light(self):
        from rangebench.render import Light

        return Light(direction_world=tuple(self.world.sun_direction_world), intensity=3.9, ambient=W.SHADOW_FACTOR)

    @cached_property
    def tiles(self) -> "_ObjectTiles":
        return _ObjectTiles(self.world, self.cam)

    def writer(self, path: Path):
        from rangebench.video import VideoWriter

        return VideoWriter(path, self.cfg.fps, self.cam.width_px, self.cam.height_px, bitrate_bps=int(self.bitrate),
                           gop=int(round(self.cfg.fps)), preset="veryfast")

    def frames(self, rr, start: int, stop: int):
        """Yield ``(i, rgb (H, W, 3) uint8, blur_px, stats or None, (ground_s, objects_s, sensor_s))``
        for frames ``start..stop-1``, equal to those of a render of all frames."""
        pc, poses, n = self.cfg.procedural, self.poses, self.n
        self.sensor.seek(start)
        for i in range(start, stop):
            pose = poses[i]
            ta = time.perf_counter()
            img = self.ground.render(pose)
            self.ground.draw_markers(img, pose, pc.markers)
            tb = time.perf_counter()
            for vp, in_view in self.tiles.tiles_with_objects(pose):
                res = rr.render([], self.cam, pose, viewport=vp, light=self.light, prepared=in_view)
                _composite_objects(img, res, vp)
            tc = time.perf_counter()
            nxt = poses[i + 1] if i + 1 < n else poses[i]
            prv = poses[i - 1] if i > 0 else poses[i]
            flow = image_flow_px(self.cam, prv, nxt) / (2 if 0 < i < n - 1 else 1)
            img, blen = self.sensor.apply(img, flow)
            stats = _image_stats(img) if i % max(1, n // 8) == 0 else None
            td = time.perf_counter()
            yield i, img, blen, stats, (tb - ta, tc - tb, td - tc)


def _new_acc() -> dict:
    return {"timings": {"ground_s": 0.0, "objects_s": 0.0, "sensor_s": 0.0, "encode_s": 0.0},
            "blur": [], "stats": [], "units": []}


def _render_serial(job: _RenderJob, folder: Path, bar) -> dict:
    from rangebench.render import Renderer

    acc = _new_acc()
    t = acc["timings"]
    with Renderer() as rr, job.writer(folder / "clip.mp4") as vw:
        for i, img, blen, stats, (g, o, s) in job.frames(rr, 0, job.n):
            te = time.perf_counter()
            vw.write(img)
            t["encode_s"] += time.perf_counter() - te
            t["ground_s"] += g
            t["objects_s"] += o
            t["sensor_s"] += s
            acc["blur"].append(blen)
            if stats is not None:
                acc["stats"].append(stats)
            bar.advance()
    return acc


def render_units(job: _RenderJob, unit_dir: Path) -> list:
    """The ``schedule.Unit`` s of a sharded render: ranges of ``RENDER_UNIT_FRAMES``
    frames (the encode is in frame order in one process, so the unit size never changes
    the clip)."""
    from rangebench.schedule import Unit

    L = RENDER_UNIT_FRAMES
    out = []
    for a in range(0, job.n, L):
        b = min(job.n, a + L)
        out.append(Unit(f"frames {a}-{b - 1}", render_frame_range,
                        (job.cfg, _size_of(job), job.n, a, b, str(unit_dir / f"frames_{a:06d}.npy")), b - a))
    return out


def _size_of(job: _RenderJob):
    return None if job.cam is job.cam_full else (job.cam.width_px, job.cam.height_px)


def _unit_files(unit) -> tuple[str, str]:
    """A render unit's raw frames (``.npy``) and its record (``.json``, written last)."""
    npy = Path(unit.args[-1])
    return str(npy), str(npy.with_suffix(".json"))


def finished_units(unit_dir: Path | None) -> list[Path]:
    """The ``.json`` records of the units finished in ``unit_dir`` (each beside its ``.npy``)."""
    from rangebench.schedule import UnitFiles

    if unit_dir is None or not Path(unit_dir).is_dir():
        return []
    store = UnitFiles(Path(unit_dir))
    return [j for j in sorted(store.folder.glob("frames_*.json")) if store.finished(j, j.with_suffix(".npy"))]


def _unit_record(value: dict) -> dict:
    """A unit's result as JSON (its float32 image statistics as exact floats)."""
    return {**value, "stats": [{k: [float(x) for x in st[k]] for k in ("mean", "std")} for st in value["stats"]]}


def _unit_value(record: dict) -> dict:
    """Inverse of ``_unit_record``: the value the worker returned, bit for bit."""
    return {**record, "stats": [{k: np.array(st[k], np.float32) for k in ("mean", "std")} for st in record["stats"]]}


def render_frame_range(cfg, size, n_frames: int, start: int, stop: int, out_path: str) -> dict:
    """Worker side of a sharded render: frames ``start..stop-1`` of the render of
    ``n_frames`` frames into a raw ``(stop - start, H, W, 3)`` uint8 ``.npy`` at
    ``out_path`` (renamed into place when complete), then the returned blur lengths,
    image statistics and stage times of those frames beside it (``.json``, the mark of
    a finished unit)."""
    from rangebench.render import Renderer

    t0 = time.perf_counter()
    job = _RenderJob.get(cfg, size, n_frames)
    job.tiles, job.ground, job.sensor  # noqa: B018  (this worker's world, once per process)
    setup_s = time.perf_counter() - t0
    out_path = Path(out_path)
    acc = {"ground_s": 0.0, "objects_s": 0.0, "sensor_s": 0.0}
    blur, stats = [], []
    cpu0 = time.process_time()
    with atomic_path(out_path) as tmp:
        arr = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.uint8,
                                        shape=(stop - start, job.cam.height_px, job.cam.width_px, 3))
        with Renderer() as rr:
            for i, img, blen, st, (g, o, s) in job.frames(rr, start, stop):
                arr[i - start] = img
                blur.append(blen)
                if st is not None:
                    stats.append(st)
                acc["ground_s"] += g
                acc["objects_s"] += o
                acc["sensor_s"] += s
        arr.flush()
        del arr
    value = {"start": start, "stop": stop, "blur": blur, "stats": stats, "timings": acc,
             "cpu_s": time.process_time() - cpu0, "setup_s": setup_s}
    write_json_atomic(out_path.with_suffix(".json"), _unit_record(value))
    return value


def _reused_units(units: list, unit_dir: Path) -> dict[int, dict]:
    """Unit index -> value of the units a killed render of the same footage finished."""
    from rangebench.schedule import UnitFiles

    store = UnitFiles(Path(unit_dir))
    out = {}
    for k, u in enumerate(units):
        if store.finished(*_unit_files(u)):
            value = _unit_value(json.loads(Path(_unit_files(u)[1]).read_text()))
            if (value["start"], value["stop"]) == u.args[3:5]:  # not a range of another unit size
                out[k] = value
    return out


def _room_to_keep(job: _RenderJob, unit_dir: Path) -> bool:
    """Whether the disk holds every raw frame of the render (kept until it is finished, so
    that a killed render resumes); says so in one line when not."""
    need = job.n * job.cam.width_px * job.cam.height_px * 3 + sum(
        p.stat().st_size for p in unit_dir.glob("frames_*.npy"))
    free = shutil.disk_usage(unit_dir).free
    if free >= need + KEEP_MARGIN_BYTES:
        return True
    reporting.message(f"render {job.cfg.name}: {free / 1e9:.2f} GB free in {unit_dir}, the raw frames need "
                      f"{need / 1e9:.2f} GB: each range is deleted once encoded, so a killed render starts again")
    return False


def _render_sharded(job: _RenderJob, folder: Path, workers, bar, unit_dir: Path | None = None) -> dict:
    """Workers render frame ranges; this process encodes them in frame order as they
    arrive. Ranges finished in ``unit_dir`` by an earlier, killed render are reused."""
    from rangebench.schedule import UnitFiles, run_units

    keep = unit_dir is not None
    store = UnitFiles(Path(unit_dir) if keep else folder / ".units").open()
    unit_dir = store.folder
    shutil.rmtree(store.running, ignore_errors=True)  # a killed render's pid markers
    units = render_units(job, unit_dir)
    done = _reused_units(units, unit_dir)
    keep = keep and _room_to_keep(job, unit_dir)
    acc = _new_acc()
    acc["worker_cpu_s"] = 0.0
    acc["units_reused"] = len(done)
    todo = [u for k, u in enumerate(units) if k not in done]
    bar.skip(sum(units[k].n_frames for k in done))
    values = dict(done)
    # the world this process needs for scene.json is generated while the workers render
    side = threading.Thread(target=lambda: (job.world, job.sensor), daemon=True)
    if workers.parallel:
        side.start()
    order = {u.key: k for k, u in enumerate(units)}
    with job.writer(folder / "clip.mp4") as vw:
        encoder = _InOrderEncoder(vw, units, done, keep, acc["timings"])
        encoder.encode_ready()

        def on_done(r):
            _add_unit_timings(acc, r)
            values[order[r.key]] = r.value
            encoder.done[order[r.key]] = r.value
            bar.update(description=f"render {job.cfg.name} {job.cam.width_px}x{job.cam.height_px} "
                                   f"({len(values)}/{len(units)} units)")
            bar.advance(r.n_frames)
            encoder.encode_ready()

        run_units(todo, workers, on_done=on_done, running_dir=store.running)
    if workers.parallel:
        side.join()
    for k in range(len(units)):  # unit order: the same lists as a serial render
        acc["blur"].extend(values[k]["blur"])
        acc["stats"].extend(values[k]["stats"])
    acc["units"].sort(key=lambda row: order[row["unit"]])
    if not keep:
        store.clear()
    return acc


def _add_unit_timings(acc: dict, r) -> None:
    v = r.value
    for name in ("ground_s", "objects_s", "sensor_s"):
        acc["timings"][name] += v["timings"][name]
    acc["worker_cpu_s"] += v["cpu_s"]
    acc["units"].append({**r.timing(), "setup_s": round(v["setup_s"], 3)})


class _InOrderEncoder:
    """Feeds finished units' frames to the one encoder in frame order (``done``: unit
    index -> value, filled as units finish); a unit's files are deleted once encoded
    unless ``keep``."""

    def __init__(self, vw, units: list, done: dict, keep: bool, timings: dict):
        self.vw, self.units, self.keep, self.timings = vw, units, keep, timings
        self.done = dict(done)
        self.next = 0

    def encode_ready(self) -> None:
        while self.next in self.done:
            self.done.pop(self.next)
            path = Path(self.units[self.next].args[-1])
            te = time.perf_counter()
            frames = np.load(path, mmap_mode="r")
            for f in frames:
                self.vw.write(np.asarray(f))
            del frames
            self.timings["encode_s"] += time.perf_counter() - te
            if not self.keep:
                path.unlink()
                path.with_suffix(".json").unlink(missing_ok=True)
            self.next += 1


def _write_scene_files(job: _RenderJob, folder: Path) -> None:
    from rangebench.telemetry import write_tlog

    poses, ref, world = job.poses, job.ref, job.world
    write_tlog(folder / "clip.tlog", job.samples)
    write_camera(folder / "camera.json", job.cam, ref)
    write_poses(folder / "render_poses.npz", poses, [s.t_s for s in job.samples])
    with atomic_path(folder / "world.npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, classes=world.classes, extent_m=world.extent_m, texel_m=world.texel_m,
                                sun_direction_world=world.sun_direction_world)


def _scene_meta(job: _RenderJob, acc: dict, loop_s: float, loop_cpu_s: float, total_s: float, workers) -> dict:
    cfg, pc, cam, n, poses = job.cfg, job.cfg.procedural, job.cam, job.n, job.poses
    sensor, light, world = job.sensor, job.light, job.world
    blur_lengths, stats_acc, timings = acc["blur"], acc["stats"], acc["timings"]
    mean = np.mean([s["mean"] for s in stats_acc], axis=0)
    std = np.mean([s["std"] for s in stats_acc], axis=0)
    color = {"mean_rgb": mean.tolist(), "std_rgb": std.tolist(), "noise_sigma_dn": sensor.noise_sigma_dn,
             "blur_sigma_px": sensor.blur_sigma_px, "motion_blur_px_mean": float(np.mean(blur_lengths)),
             "motion_blur_px_max": float(np.max(blur_lengths)), "shutter_fraction": pc.sensor.shutter_fraction,
             "vignette_strength": sensor.vignette_strength, "shadow_factor": W.SHADOW_FACTOR,
             "haze_m": HAZE_M, "sky_horizon_rgb": SKY_HORIZON.tolist(), "light_intensity": light.intensity,
             "light_ambient": light.ambient, "bitrate_bps": int(job.bitrate), "encoder": ENCODER_ID,
             # pyrender shades in linear light and writes sRGB: object vertex colours were
             # linearised ((c / 255) ** 2.2, see world.srgb_to_linear_u8) for this light.
             "vertex_colors_linear": True}
    tm = {**{k: round(v, 3) for k, v in timings.items()}, "world_s": round(job.t_world, 3),
          "loop_s": round(loop_s, 3), "total_s": round(total_s, 3),
          "frames_per_s": round(n / loop_s, 3) if loop_s > 0 else None,
          # CPU seconds per frame (all threads, workers included): the machine may be shared
          "cpu_s_per_frame": round(loop_cpu_s / n, 3), "workers": workers.describe()}
    if acc["units"]:
        tm["units"] = acc["units"]
    if "units_reused" in acc:  # ranges an earlier, killed render had finished
        tm["units_reused"] = acc["units_reused"]
    return {
        "name": cfg.name, "kind": "procedural", "world": pc.world, "renderer_version": RENDERER_VERSION,
        "width_px": cam.width_px, "height_px": cam.height_px, "fps": cfg.fps, "n_frames": n,
        "sequence_length": cfg.sequence_length, "n_sequences": n // cfg.sequence_length,
        "allowed_classes": list(cfg.allowed_classes), "ground_classes": {str(k): v for k, v in W.GROUND_CLASSES.items()},
        "sun_direction_world": world.sun_direction_world.tolist(), "color_stats": color,
        "primitives": [p.to_dict() for p in world.primitives], "markers": [m.model_dump(mode="json") for m in pc.markers],
        "config": cfg.model_dump(mode="json"), "timings": tm,
        "altitude_m": [float(min(p.position_m[2] for p in poses)), float(max(p.position_m[2] for p in poses))],
    }


class _ObjectTiles:
    """Objects are rasterised in tiles of one fixed size (pyrender binds prepared meshes
    to one GL context, i.e. one viewport size) and only in the tiles whose view frustum
    some object's bounding box meets: on a software GL, cost follows the pixels drawn."""

    GRID = 8

    def __init__(self, world: W.World, cam: CameraModel):
        from rangebench.render import Renderer

        self.cam = cam
        self.w = int(np.ceil(cam.width_px / self.GRID))
        self.h = int(np.ceil(cam.height_px / self.GRID))
        clusters = world.mesh_clusters()
        self.prepared = Renderer.prepare([m for m, _ in clusters])
        self.corners = np.stack([c for _, c in clusters]) if clusters else np.zeros((0, 8, 3))

    def tiles_with_objects(self, pose: CameraPose) -> list[tuple[tuple[int, int, int, int], list]]:
        """(viewport (x0, y0, w, h), prepared meshes in its view) to render. Plane tests
        through the camera centre, so boxes partly behind the camera are handled
        exactly (conservatively)."""
        if not len(self.corners):
            return []
        cam = self.cam
        pc = pose.world_to_cam(self.corners.reshape(-1, 3)).reshape(-1, 8, 3)
        x, y, z = pc[..., 0] * cam.fx, pc[..., 1] * cam.fy, pc[..., 2]
        keep = np.flatnonzero(~(z < 0.05).all(axis=1))
        x, y, z = x[keep], y[keep], z[keep]
        out = []
        cols = [min(i * self.w, cam.width_px - self.w) for i in range(self.GRID)]
        rows = [min(j * self.h, cam.height_px - self.h) for j in range(self.GRID)]
        # Which boxes fall inside each column band / row band (side planes of the tile).
        col_hit = [~((x - (x0 - cam.cx) * z < 0).all(axis=1) | (((x0 + self.w) - cam.cx) * z - x < 0).all(axis=1))
                   for x0 in cols]
        row_hit = [~((y - (y0 - cam.cy) * z < 0).all(axis=1) | (((y0 + self.h) - cam.cy) * z - y < 0).all(axis=1))
                   for y0 in rows]
        for y0, rh in zip(rows, row_hit):
            if not rh.any():
                continue
            for x0, ch in zip(cols, col_hit):
                sel = keep[rh & ch]
                if len(sel):
                    out.append(((x0, y0, self.w, self.h), [self.prepared[i] for i in sel]))
        return out


def _composite_objects(img: np.ndarray, res, vp) -> None:
    """Draw a tile's object pixels over the ground, hazed by their depth."""
    x0, y0, w, h = vp
    m = np.isfinite(res.depth_m)
    if not m.any():
        return
    band = img[y0:y0 + h, x0:x0 + w]
    obj = res.rgba[..., :3][m].astype(np.float32)
    hz = (1 - np.exp(-res.depth_m[m] / HAZE_M))[:, None]
    band[m] = (obj * (1 - hz) + SKY_HORIZON * hz).astype(np.uint8)


def _image_stats(img: np.ndarray) -> dict:
    small = img[::4, ::4].reshape(-1, 3).astype(np.float32)
    return {"mean": small.mean(axis=0), "std": small.std(axis=0)}
