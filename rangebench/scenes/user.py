"""User footage: a real drone clip with its telemetry (MAVLink .tlog or DJI .SRT),
intrinsics (FOV or explicit) and a ground source (mask image, mask video, the classical
segmenter, or an ultralytics segmentation model). Same API as procedural footage; the
surface is the ground plane (``ground.ground_z_m``) and there are no occluder meshes."""

from __future__ import annotations

import logging
from collections import OrderedDict
from pathlib import Path

import cv2
import numpy as np

from rangebench import camera
from rangebench.errors import RangebenchError, file_error
from rangebench.scenes.config import SceneConfig, config_source
from rangebench.scenes.footage import SceneFootage

log = logging.getLogger(__name__)

CLASSICAL_CLASSES = {0: "other", 1: "paved", 2: "grass"}


def classical_segment(rgb: np.ndarray, work_px: int = 960) -> np.ndarray:
    """Flat-ground labels (H, W) uint8 from colour and texture statistics: 1 paved (low
    saturation, low local texture, mid brightness), 2 grass (green hue, moderately
    smooth), 0 anything else. Runs on a ``work_px``-wide copy and is upsampled."""
    h, w = rgb.shape[:2]
    s = min(1.0, work_px / w)
    small = cv2.resize(rgb, (max(1, int(w * s)), max(1, int(h * s))), interpolation=cv2.INTER_AREA) if s < 1 else rgb
    hsv = cv2.cvtColor(small, cv2.COLOR_RGB2HSV)
    gray = cv2.cvtColor(small, cv2.COLOR_RGB2GRAY).astype(np.float32)
    k = (9, 9)
    mu = cv2.blur(gray, k)
    tex = np.sqrt(np.maximum(cv2.blur(gray * gray, k) - mu * mu, 0))
    hue, sat, val = hsv[..., 0], hsv[..., 1], hsv[..., 2]
    paved = (sat < 55) & (tex < 14) & (val > 55) & (val < 235)
    grass = (hue >= 30) & (hue <= 90) & (sat > 50) & (tex < 30) & (val > 30)
    lab = np.zeros(small.shape[:2], np.uint8)
    lab[grass] = 2
    lab[paved] = 1
    # Remove speckle: a majority filter via a small median.
    lab = cv2.medianBlur(lab, 5)
    if s < 1:
        lab = cv2.resize(lab, (w, h), interpolation=cv2.INTER_NEAREST)
    return lab


def telemetry_record(tl) -> dict:
    """What a scene (``scenes info``) and a run's manifest say of the telemetry behind the
    poses: the file, where the heights come from, the user-given values, what was skipped."""
    return {"file": tl.name, "source": tl.source, "height": tl.height, "user_given": dict(tl.user_given),
            "bad_values": tl.bad_values.get("count", 0), "discontinuities": list(tl.discontinuities)}


class UserFootage(SceneFootage):
    """A user's clip. Checks on open: the clip opens (frame count and size are read), the
    telemetry covers the clip, the mask size matches; each failure is one clear line."""

    kind = "user"

    def __init__(self, cfg: SceneConfig):
        from rangebench.telemetry import load_telemetry, poses_for_frames
        from rangebench.video import probe

        u = cfg.user
        self.config = cfg
        self.name = cfg.name
        self.clip_path = Path(u.clip)
        self.folder = self.clip_path.parent
        info = probe(self.clip_path)
        self.n_frames, self.fps = int(info["n_frames"]), float(info["fps"])
        if self.n_frames < 1:
            raise file_error(self.clip_path, "the clip has no frames")
        W, H = info["width_px"], info["height_px"]
        where = config_source(cfg) or cfg.name
        cc = cfg.camera
        try:
            if cc.width_px and cc.height_px and (cc.width_px, cc.height_px) != (W, H):
                if abs(cc.width_px / cc.height_px - W / H) > 1e-3:
                    raise RangebenchError(f"{where}: camera: configured {cc.width_px}x{cc.height_px} but "
                                          f"{self.clip_path} is {W}x{H} (different aspect ratio)")
                self.camera = cc.model().scaled(W, H)
            else:
                self.camera = cc.model(W, H)
        except ValueError as e:
            raise RangebenchError(f"{where}: camera: {e}") from None
        self.sequence_length = cfg.sequence_length
        n_seq = self.n_frames // self.sequence_length
        self.n_sequences = min(n_seq, cfg.n_sequences) if cfg.n_sequences else n_seq
        if self.n_sequences < 1:
            log.warning("%s: clip has %d frames, shorter than one %d-frame sequence", self.clip_path,
                        self.n_frames, self.sequence_length)
            self.n_sequences = 1
        tel = Path(u.telemetry_file)
        tl = load_telemetry(tel, time_offset_s=u.time_offset_s, **u.telemetry_values)
        self.tlog_path = tel if tel.suffix.lower() == ".tlog" else None
        self.telemetry_path = tel
        self.telemetry_record = telemetry_record(tl)
        # The world origin: the first telemetry fix (the take-off point's height is 0).
        s0 = tl.samples[0]
        self.geo_ref = camera.GeoReference(s0.lat_deg, s0.lon_deg, cfg.geo.ground_alt_m)
        self.poses = poses_for_frames(tl, self.n_frames, self.fps, self.geo_ref,
                                      mount_pitch_rad=float(np.radians(u.mount_pitch_deg)))
        g = u.ground
        self.ground_z_m = g.ground_z_m
        self.ground_classes = dict(g.classes)
        self._mask_cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._static_mask = None
        self._mask_video = None
        self._model = None
        if g.mask_image is not None:
            self._static_mask = self._read_mask_image(Path(g.mask_image), W, H)
        elif g.mask_video is not None:
            mv = probe(g.mask_video)
            if (mv["width_px"], mv["height_px"]) != (W, H):
                raise file_error(g.mask_video, f"mask video is {mv['width_px']}x{mv['height_px']}, the clip is {W}x{H}")
            if mv["n_frames"] < self.n_frames:
                raise file_error(g.mask_video, f"mask video has {mv['n_frames']} frames, the clip has {self.n_frames}")
            self._mask_video = Path(g.mask_video)
        elif g.segmenter == "classical":
            if set(self.ground_classes) != set(CLASSICAL_CLASSES):
                self.ground_classes = dict(CLASSICAL_CLASSES)
        elif g.model is not None:
            if not Path(g.model).is_file():
                raise file_error(g.model, "segmentation model file not found")
        self.allowed_classes = tuple(cfg.allowed_classes)
        unknown = [c for c in self.allowed_classes if c not in self.ground_classes.values()]
        if unknown and g.model is None:
            raise RangebenchError(f"{where}: allowed_classes: {', '.join(unknown)} not among the ground classes "
                                  f"({', '.join(self.ground_classes.values())})")
        self.sun_direction_world = np.array([0.0, 0.0, -1.0])
        self._stats = None

    @staticmethod
    def _read_mask_image(path: Path, W: int, H: int) -> np.ndarray:
        if not path.is_file():
            raise file_error(path, "mask image not found")
        m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if m is None:
            raise file_error(path, "not a readable image")
        if m.ndim == 3:
            m = m[..., 0]
        if m.shape != (H, W):
            raise file_error(path, f"mask is {m.shape[1]}x{m.shape[0]}, the clip is {W}x{H}")
        return m.astype(np.int64)

    def class_map(self, frame: int) -> np.ndarray:
        """(H, W) int64 class ids of frame ``frame``'s pixels."""
        frame = self._check_frame(frame)
        if self._static_mask is not None:
            return self._static_mask
        if frame in self._mask_cache:
            return self._mask_cache[frame]
        g = self.config.user.ground
        if self._mask_video is not None:
            from rangebench.video import read_frame

            m = read_frame(self._mask_video, frame)[..., 0].astype(np.int64)
        else:
            from rangebench.video import read_frame

            rgb = read_frame(self.clip_path, frame)
            m = classical_segment(rgb).astype(np.int64) if g.segmenter == "classical" else self._model_segment(rgb)
        self._mask_cache[frame] = m
        while len(self._mask_cache) > 8:
            self._mask_cache.popitem(last=False)
        return m

    def _model_segment(self, rgb: np.ndarray) -> np.ndarray:
        """Ultralytics segmentation model (user path): class = model class index + 1, 0 = none."""
        if self._model is None:
            from rangebench.detect.segment import SegmentationModel

            self._model = SegmentationModel(self.config.user.ground.model)
            self.ground_classes = {0: "other", **{k + 1: v for k, v in self._model.names.items()}}
        masks, cls = self._model.masks(rgb)
        out = np.zeros(rgb.shape[:2], np.int64)
        for m, c in zip(masks, cls):  # largest first: smaller instances stay on top
            out[m] = c + 1
        return out

    def surface_points(self, frame: int, uv_px):
        """Ground-plane points (n, 3) of pixels ``uv_px`` (n, 2) and the mask class at each
        pixel (n,); -1 / NaN where the ray misses the ground (sky)."""
        frame = self._check_frame(frame)
        uv = np.atleast_2d(np.asarray(uv_px, float))
        hit = camera.pixel_to_ground(self.camera, self.poses[frame], uv, self.ground_z_m)
        cm = self.class_map(frame)
        H, W = cm.shape
        c = np.clip(np.floor(uv[:, 0]).astype(int), 0, W - 1)
        r = np.clip(np.floor(uv[:, 1]).astype(int), 0, H - 1)
        ids = np.where(hit.hit, cm[r, c], -1)
        pts = np.where(hit.hit[:, None], hit.point_m, np.nan)
        return pts, ids

    def ground_class_at_world(self, xy_m, frame: int = 0) -> np.ndarray:
        """Class ids (n,) of world ground points seen in ``frame`` (-1 outside the image)."""
        xy = np.atleast_2d(np.asarray(xy_m, float))
        pts = np.c_[xy[:, :2], np.full(len(xy), self.ground_z_m)]
        pr = camera.project(self.camera, self.poses[self._check_frame(frame)], pts)
        cm = self.class_map(frame)
        ids = np.full(len(xy), -1, np.int64)
        v = pr.visible
        ids[v] = cm[np.floor(pr.uv_px[v, 1]).astype(int), np.floor(pr.uv_px[v, 0]).astype(int)]
        return ids

    def color_stats(self) -> dict:
        """Mean/std per channel over a few frames and an estimate of the noise sigma
        (Immerkaer's Laplacian method); real footage needs no added blur."""
        if self._stats is None:
            idx = sorted(set(np.linspace(0, self.n_frames - 1, min(4, self.n_frames)).astype(int)))
            means, stds, sig = [], [], []
            for i, rgb in self.frames(0, None, max(1, idx[1] - idx[0]) if len(idx) > 1 else 1):
                small = rgb[::4, ::4].reshape(-1, 3).astype(np.float32)
                means.append(small.mean(0))
                stds.append(small.std(0))
                g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
                lap = cv2.filter2D(g, -1, np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32))
                sig.append(float(np.sqrt(np.pi / 2) * np.abs(lap).mean() / 6))
                if len(means) >= 4:
                    break
            self._stats = {"mean_rgb": np.mean(means, 0).tolist(), "std_rgb": np.mean(stds, 0).tolist(),
                           "noise_sigma_dn": float(np.median(sig)), "blur_sigma_px": 0.0,
                           "motion_blur_px_mean": 0.0}
        return dict(self._stats)
