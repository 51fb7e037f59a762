"""Synthetic training / held-out windows: motions -> 3-D COCO keypoints -> random drone
cameras -> detector-like 2-D keypoint tracks.

Per view of a motion: a camera at altitude 8-60 m looks at the character from a slant
range of 5-200 m (log-uniform, so near and far are both well represented) with a
random heading and character yaw; the gimbal pitch is in -60..-15 deg and aims
roughly at the character (a random offset inside the central part of the frame; the
view is never steeper than 65 deg down). The
drone drifts at up to 2 m/s during the window. The keypoints are projected
(``rangebench.camera.project``, all frames in one call) and then corrupted the way a
pose detector degrades with the person's image height ``H`` (px, from
``camera.person_height_px``) at a corruption ``level`` (0 clean, 1 detector-like,
2 heavy):

- pixel noise, sigma = level x (0.015 H + 1.0) px: larger relative to the body as the
  person gets smaller;
- keypoint dropout (conf below the 0.5 cut), temporally correlated, probability
  level x (0.03 + 0.9 sigmoid((60 - H) / 12)), more for face, wrists and ankles;
- missed frames (the detector loses the person), in bursts, probability
  level x (0.02 + 0.6 sigmoid((45 - H) / 8)).

Keypoint definitions differ between body models, annotators and detectors: the anny
body's keypoint regressor and the FK keypoints of ``rangebench.bodies.keypoints`` differ
by a time-constant 2-7 % of the person's height (face ~10 cm lower), and a classifier
trained on one definition misreads the other (measured on a park placement run's
ground truth: 5/10 sequences right before, against 8/8 on the FK keypoints of the same
motions). So the shipped model trains on both definitions (``keypoints="mixed"``: anny
keypoints for odd motion seeds) and every view adds constant per-joint 3-D offsets
(sd 5 cm face, 3 cm body) to the skeleton. Half the views use the mirror image of the
motion (left/right swapped), a valid
performance of the same intent with the other hand. The observed 60 frames then go
through the same gap handling as detected tracks
(``normalize.fill_gaps``); the 30 future frames are the clean projection (the
forecast target). Train and held-out sets use disjoint motion seeds.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.special import expit, ndtr

from rangebench import camera
from rangebench.intent import normalize as nz
from rangebench.types import INTENTS

log = logging.getLogger(__name__)

# (intent, motion_seed, n_frames) -> (T, 17, 3) metres in the character frame
KeypointSource = Callable[[str, int, int], np.ndarray]

SPLIT_BASE = {"train": 0, "test": 50_000_000}
SEEDS_PER_SPLIT_SEED = 100_000
# face 0-4, shoulders 5-6, elbows 7-8, wrists 9-10, hips 11-12, knees 13-14, ankles 15-16
# COCO index of each keypoint's mirror image (left <-> right)
MIRROR = (0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15)
_DROP_WEIGHT = np.array([1.3] * 5 + [0.7, 0.7, 1.0, 1.0, 1.3, 1.3, 0.8, 0.8, 1.0, 1.0, 1.2, 1.2])


def motion_library_source(intent: str, motion_seed: int, n_frames: int, variety: bool = False) -> np.ndarray:
    """3-D COCO keypoints (T, 17, 3) of the project's procedural motion library."""
    from rangebench.bodies.keypoints import coco_keypoints_3d
    from rangebench.bodies.motions import generate_motion

    m = generate_motion(intent, motion_seed, n_frames=n_frames, fps=30, variety=variety)
    return np.asarray(coco_keypoints_3d(m), float)


_ANNY = {}


def anny_keypoints_source(intent: str, motion_seed: int, n_frames: int, variety: bool = False) -> np.ndarray:
    """3-D COCO keypoints (T, 17, 3) of the same motion on the anny body (its keypoint
    regressor on the posed mesh: the definition the placement ground truth uses)."""
    from rangebench.bodies import generate_motion, get_body

    if "body" not in _ANNY:
        _ANNY["body"] = get_body("anny", lod="low")
    posed = _ANNY["body"].pose(generate_motion(intent, motion_seed, n_frames=n_frames, fps=30, variety=variety))
    return np.stack([posed.keypoints_3d(t) for t in range(n_frames)]).astype(float)


KEYPOINT_SOURCES = {"fk": motion_library_source, "anny": anny_keypoints_source}


def mixed_keypoints_source(intent: str, motion_seed: int, n_frames: int, variety: bool = False) -> np.ndarray:
    """FK keypoints for even motion seeds, anny-regressor keypoints for odd ones."""
    return KEYPOINT_SOURCES["anny" if motion_seed % 2 else "fk"](intent, motion_seed, n_frames, variety)


KEYPOINT_SOURCES["mixed"] = mixed_keypoints_source


def with_variety(source: KeypointSource) -> KeypointSource:
    """The same keypoint source on the motion library's ``variety=True`` motions."""
    def varied(intent: str, motion_seed: int, n_frames: int) -> np.ndarray:
        return source(intent, motion_seed, n_frames, True)

    return varied


def definition_jitter(rng: np.random.Generator, body: np.ndarray) -> np.ndarray:
    """Another skeleton's keypoint definition (T, 17, 3): hip width x 0.75-1.35 and
    shoulder width x 0.9-1.12 about their midpoints, hips shifted up or down by up to
    8 cm (mocap hip joints vs COCO hips), the face up or down by up to 5 cm."""
    b = body.copy()
    for (l, r), lo, hi in (((11, 12), 0.75, 1.35), ((5, 6), 0.9, 1.12)):
        mid = 0.5 * (b[:, l] + b[:, r])
        k = rng.uniform(lo, hi)
        b[:, l], b[:, r] = mid + k * (b[:, l] - mid), mid + k * (b[:, r] - mid)
    b[:, 11:13, 2] += rng.uniform(-0.08, 0.08)
    b[:, 0:5, 2] += rng.uniform(-0.05, 0.05)
    return b


def motion_seed(split: str, seed: int, k: int) -> int:
    """The k-th motion seed of a split: train and test ranges never overlap."""
    if k >= SEEDS_PER_SPLIT_SEED:
        raise ValueError(f"at most {SEEDS_PER_SPLIT_SEED} motions per class")
    return SPLIT_BASE[split] + seed * SEEDS_PER_SPLIT_SEED + k


@dataclass(frozen=True)
class DataConfig:
    """Size and sampling ranges of a synthetic window set."""

    n_motions_per_class: int = 60
    views_per_motion: int = 6
    n_frames: int = 150
    window: int = 60
    horizon: int = 30
    levels: tuple[float, ...] = (0.0, 0.5, 1.0, 1.5)
    level_probs: tuple[float, ...] = (0.15, 0.25, 0.35, 0.25)
    min_present: float = 0.6
    altitude_m: tuple[float, float] = (8.0, 60.0)
    pitch_deg: tuple[float, float] = (-60.0, -15.0)
    slant_range_m: tuple[float, float] = (5.0, 200.0)
    max_depression_deg: float = 65.0
    mirror: bool = True
    keypoint_offset_m: tuple[float, float] = (0.05, 0.03)  # sd of per-window joint offsets: face, body
    keypoints: str = "fk"  # 3-D keypoint definition when no source is given: fk | anny | mixed
    variety: bool = False  # the motion library's variety=True motions (walking, one-handed, dance steps...)
    definition_jitter: bool = False  # per-view hip/shoulder width and hip/face height changes
    augment: bool = False  # domain augmentation (domain_augment): speed, turns, sway, arm amplitude / phase
    none_view_factor: int = 1  # views of each "none" motion = this x views_per_motion (a more varied class)
    max_drift_mps: float = 2.0
    fps: float = 30.0
    sizes_px: tuple[tuple[int, int], ...] = ((3840, 2160), (1920, 1080))
    dfov_deg: tuple[float, float] = (75.0, 85.0)
    classes: tuple[str, ...] = field(default=INTENTS)

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


@dataclass
class WindowSet:
    """N windows: observed ``obs_xy`` (N, W, 17, 2) px and ``obs_conf`` (N, W, 17)
    (gap-filled), clean future ``fut_xy`` (N, H, 17, 2) px and ``fut_valid`` (N, H, 17),
    ``label`` (N,) class index, ``motion_seed``, ``level``, ``person_height_px``,
    ``slant_range_m`` (N,)."""

    obs_xy: np.ndarray
    obs_conf: np.ndarray
    fut_xy: np.ndarray
    fut_valid: np.ndarray
    label: np.ndarray
    motion_seed: np.ndarray
    level: np.ndarray
    person_height_px: np.ndarray
    slant_range_m: np.ndarray
    classes: tuple[str, ...] = INTENTS

    def __len__(self) -> int:
        return int(self.label.shape[0])

    def subset(self, idx) -> "WindowSet":
        idx = np.asarray(idx)
        return WindowSet(*(getattr(self, k)[idx] for k in ("obs_xy", "obs_conf", "fut_xy", "fut_valid", "label",
                                                           "motion_seed", "level", "person_height_px",
                                                           "slant_range_m")), classes=self.classes)

    def tensors(self) -> dict[str, np.ndarray]:
        """Model inputs and targets: ``feats``/``mask`` of the observed window and the
        future ``target`` (N, H, 17, 2) / ``target_mask`` (N, H, 17), hip-centred per
        frame and in the observed window's scale."""
        feats, mask = nz.normalize_keypoints(self.obs_xy, self.obs_conf)
        _, scale = nz.normalization_transform(self.obs_xy, self.obs_conf)
        # body-relative targets: each future frame about its own (clean) hip centre,
        # in the observed window's scale
        fut_centre, _ = nz.normalization_transform(self.fut_xy, self.fut_valid.astype(np.float64))
        tgt = (self.fut_xy - fut_centre[:, :, None, :]) / scale[:, None, None, None]
        # a future joint far outside the observed body (degenerate scale) is no target
        tmask = self.fut_valid & np.isfinite(tgt).all(axis=-1) & (np.abs(tgt) <= nz.CLIP).all(axis=-1)
        return {"feats": feats, "mask": mask, "target": np.where(tmask[..., None], tgt, 0.0).astype(np.float32),
                "target_mask": tmask.astype(np.float32), "label": self.label.astype(np.int64)}


def sample_view(rng: np.random.Generator, cfg: DataConfig):
    """One random drone view: (camera model, pose at frame 0, drift velocity (3,) m/s,
    character anchor (3,) m, character yaw rad, slant range m)."""
    w, h = cfg.sizes_px[rng.integers(len(cfg.sizes_px))]
    cam = camera.intrinsics(w, h, dfov_deg=float(rng.uniform(*cfg.dfov_deg)))
    alt = float(rng.uniform(*cfg.altitude_m))
    # no steeper than max_depression_deg: a gimbal at -60 deg cannot frame a person
    # right under the drone (and from above the body foreshortens to nothing)
    lo = max(cfg.slant_range_m[0], alt / math.sin(math.radians(cfg.max_depression_deg)))
    slant = float(math.exp(rng.uniform(math.log(lo), math.log(max(cfg.slant_range_m[1], lo * 1.01)))))
    ground = math.sqrt(max(slant ** 2 - alt ** 2, 0.0))
    heading = float(rng.uniform(0, 2 * math.pi))  # MAVLink yaw: 0 north, clockwise
    anchor = np.array([ground * math.sin(heading), ground * math.cos(heading), 0.0])
    depression = math.atan2(alt, ground)
    # aim near the character: an offset inside the central ~60% of the frame
    pitch = -depression + rng.uniform(-0.3, 0.3) * math.radians(cam.vfov_deg)
    pitch = float(np.clip(pitch, math.radians(cfg.pitch_deg[0]), math.radians(cfg.pitch_deg[1])))
    yaw = heading + rng.uniform(-0.3, 0.3) * math.radians(cam.hfov_deg)
    pose = camera.camera_pose([0.0, 0.0, alt], pitch_rad=pitch, yaw_rad=yaw)
    if not camera.project(cam, pose, anchor[None] + [0, 0, 0.9]).visible[0]:
        pitch = float(np.clip(-depression, math.radians(cfg.pitch_deg[0]), math.radians(cfg.pitch_deg[1])))
        pose = camera.camera_pose([0.0, 0.0, alt], pitch_rad=pitch, yaw_rad=heading)
    d = rng.uniform(0, 2 * math.pi)
    drift = rng.uniform(0, cfg.max_drift_mps) * np.array([math.cos(d), math.sin(d), rng.uniform(-0.2, 0.2)])
    return cam, pose, drift, anchor, float(rng.uniform(0, 2 * math.pi)), slant


def _correlated_uniform(rng: np.random.Generator, shape: tuple[int, ...], width: int) -> np.ndarray:
    """Uniform(0, 1) marginals, correlated over ``width`` frames along axis 0 (events
    such as dropouts and misses come in bursts, as with a real detector)."""
    z = rng.standard_normal((shape[0] + width - 1, *shape[1:]))
    c = np.cumsum(z, axis=0)
    c = np.concatenate([np.zeros((1, *shape[1:])), c], axis=0)
    return ndtr((c[width:] - c[:-width]) / math.sqrt(width))


def corrupt(rng: np.random.Generator, uv_px: np.ndarray, in_image: np.ndarray, height_px: float, level: float):
    """Detector-like corruption of clean projections (see the module docstring).

    ``uv_px`` (T, 17, 2), ``in_image`` (T, 17) -> xy (T, 17, 2), conf (T, 17),
    present (T,) bool.
    """
    T = uv_px.shape[0]
    H = max(float(height_px), 1.0)
    xy = uv_px.astype(np.float64).copy()
    if level <= 0:
        conf = np.where(in_image, 0.95, 0.0)
        return xy, conf, np.ones(T, bool)
    xy += rng.standard_normal(xy.shape) * level * (0.015 * H + 1.0)
    p_drop = np.clip(level * (0.03 + 0.9 * expit((60.0 - H) / 12.0)) * _DROP_WEIGHT, 0.0, 0.97)
    dropped = _correlated_uniform(rng, (T, 17), 5) < p_drop[None]
    p_miss = min(level * (0.02 + 0.6 * expit((45.0 - H) / 8.0)), 0.95)
    present = _correlated_uniform(rng, (T,), 9) >= p_miss
    mean_conf = 0.92 - 0.3 * expit((80.0 - H) / 20.0)
    conf = np.clip(rng.normal(mean_conf, 0.08, (T, 17)), CONF_MIN_VALID, 1.0)
    conf = np.where(dropped, rng.uniform(0.0, 0.45, (T, 17)), conf)
    conf = np.where(in_image, conf, 0.0)
    return xy, conf, present


CONF_MIN_VALID = nz.CONF_THRESHOLD + 0.01


def _project_view(kp3d: np.ndarray, cam, pose, drift, anchor, yaw_char: float, fps: float):
    """Project character-frame keypoints (T, 17, 3) -> uv (T, 17, 2), in_image (T, 17).

    The drone's drift is applied as the opposite motion of the points in front of a
    fixed camera, so all frames project in one call."""
    T = kp3d.shape[0]
    c, s = math.cos(-yaw_char), math.sin(-yaw_char)  # yaw clockwise from north, as MAVLink
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    t = (np.arange(T) / fps)[:, None, None]
    world = kp3d @ Rz.T + anchor - drift[None, None, :] * t
    pr = camera.project(cam, pose, world.reshape(-1, 3))
    return pr.uv_px.reshape(T, 17, 2), pr.visible.reshape(T, 17)


def fixed_view_track(kp3d: np.ndarray, *, altitude_m: float, ground_range_m: float, size_px=(3840, 2160),
                     dfov_deg: float = 82.0, yaw_char_rad: float | None = None, fps: float = 30.0):
    """Clean keypoints of a 3-D track (T, 17, 3) (character frame) seen by a hovering
    drone camera ``ground_range_m`` away at ``altitude_m``, aimed at the body's start
    point; the character faces the drone at its start unless ``yaw_char_rad`` is given.
    Returns xy (T, 17, 2) px, conf (T, 17) (0.95 in the image, 0 outside) and the
    standing person's image height (px) at the start."""
    cam = camera.intrinsics(int(size_px[0]), int(size_px[1]), dfov_deg=dfov_deg)
    start = kp3d[0, 11:13].mean(axis=0)
    anchor = np.array([0.0, float(ground_range_m), 0.0]) - [start[0], start[1], 0.0]
    pitch = -math.atan2(altitude_m - 0.9, ground_range_m)
    pose = camera.camera_pose([0.0, 0.0, float(altitude_m)], pitch_rad=pitch, yaw_rad=0.0)
    # facing the drone (south, -y) means turning the +y-facing character by pi
    yaw = math.pi if yaw_char_rad is None else float(yaw_char_rad)
    uv, vis = _project_view(kp3d, cam, pose, np.zeros(3), anchor, yaw, fps)
    hpx = float(camera.person_height_px(cam, pose, np.array([[0.0, ground_range_m, 0.0]]))[0])
    return uv, np.where(vis, 0.95, 0.0), hpx


def make_windows(split: str, seed: int, cfg: DataConfig | None = None, *, source: KeypointSource | None = None,
                 level: float | None = None, on_progress: Callable[[int, int], None] | None = None) -> WindowSet:
    """Build a window set.

    ``split`` "train" or "test" picks a disjoint range of motion seeds; ``seed`` picks the
    set inside it (motions, cameras, corruption). ``level`` fixes the corruption level
    (else sampled from ``cfg.levels``). ``source`` gives the 3-D keypoints (default: the
    project's motion library with ``cfg.keypoints`` as the keypoint definition).
    Windows whose observed frames hold the person less than ``cfg.min_present`` of the
    time are dropped, as the evaluator drops them.
    """
    if split not in SPLIT_BASE:
        raise ValueError(f"split must be one of {', '.join(SPLIT_BASE)}, got {split!r}")
    cfg = cfg or DataConfig()
    if source is None and cfg.keypoints not in KEYPOINT_SOURCES:
        raise ValueError(f"keypoints must be one of {', '.join(KEYPOINT_SOURCES)}, got {cfg.keypoints!r}")
    if source is None:
        source = KEYPOINT_SOURCES[cfg.keypoints]
        source = with_variety(source) if cfg.variety else source
    rng = np.random.default_rng([list(SPLIT_BASE).index(split), seed])
    out: dict[str, list] = {k: [] for k in _WINDOW_KEYS}
    total = len(cfg.classes) * cfg.n_motions_per_class
    done = dropped = 0
    for k in range(cfg.n_motions_per_class):
        for ci, intent in enumerate(cfg.classes):
            ms = motion_seed(split, seed, k)
            kp = np.asarray(source(intent, ms, cfg.n_frames), float)
            n_views = cfg.views_per_motion * (cfg.none_view_factor if intent == "none" else 1)
            dropped += add_views(rng, kp, ci, ms, n_views, cfg, level, out)
            done += 1
            if on_progress:
                on_progress(done, total)
    log.info("%s set seed %d: %d windows, %d dropped (too little data)", split, seed, len(out["label"]), dropped)
    return window_set(out, cfg.classes)


_WINDOW_KEYS = ("obs_xy", "obs_conf", "fut_xy", "fut_valid", "label", "motion_seed", "level", "person_height_px",
                "slant_range_m")


def window_set(out: dict[str, list], classes) -> WindowSet:
    """The ``WindowSet`` of the per-window lists that ``add_views`` filled."""
    if not out["label"]:
        raise ValueError("no window kept: every view had too little data")
    f32 = {"obs_xy", "obs_conf", "fut_xy", "person_height_px", "slant_range_m", "level"}
    arrays = {k: np.asarray(v, dtype=np.float32 if k in f32 else None) for k, v in out.items()}
    arrays["fut_valid"] = arrays["fut_valid"].astype(bool)
    return WindowSet(**arrays, classes=tuple(classes))


def add_views(rng: np.random.Generator, kp: np.ndarray, ci: int, ms: int, n_views: int, cfg: DataConfig,
              level: float | None, out: dict[str, list]) -> int:
    """Append ``n_views`` random drone views of one 3-D keypoint track ``kp`` (T, 17, 3)
    (class index ``ci``, motion id ``ms``) to ``out``; returns how many were dropped for
    too little data."""
    W, Hz = cfg.window, cfg.horizon
    if kp.ndim != 3 or kp.shape[1:] != (17, 3) or kp.shape[0] < W + Hz:
        raise ValueError(f"keypoint source gave {kp.shape} for class {ci}, need (>= {W + Hz}, 17, 3)")
    mirrored = kp[:, MIRROR] * np.array([-1.0, 1.0, 1.0])
    dropped = 0
    for _ in range(n_views):
        start = int(rng.integers(0, kp.shape[0] - (W + Hz) + 1))
        # half the views see the mirror-image performance (the other hand):
        # the same intent, twice the variety for free
        body = mirrored if cfg.mirror and rng.random() < 0.5 else kp
        # another keypoint definition: constant per-joint offsets for the window
        sd = np.where(np.arange(17) < 5, cfg.keypoint_offset_m[0], cfg.keypoint_offset_m[1])
        body = body + rng.normal(0.0, 1.0, (17, 3)) * sd[:, None]
        if cfg.definition_jitter:
            body = definition_jitter(rng, body)
        seg = body[start:start + W + Hz]
        if cfg.augment:
            seg = domain_augment(rng, body, start, W + Hz, cfg.fps)
        cam, pose, drift, anchor, yaw_char, slant = sample_view(rng, cfg)
        uv, vis = _project_view(seg, cam, pose, drift, anchor, yaw_char, cfg.fps)
        hpx = float(camera.person_height_px(cam, pose, anchor[None])[0])
        lv = float(level if level is not None else rng.choice(cfg.levels, p=cfg.level_probs))
        xy, conf, present = corrupt(rng, uv[:W], vis[:W], hpx, lv)
        xy, conf = nz.fill_gaps(xy, conf, present)
        if (conf >= nz.CONF_THRESHOLD).any(axis=1).mean() < cfg.min_present:
            dropped += 1
            continue
        for key, val in (("obs_xy", xy), ("obs_conf", conf), ("fut_xy", uv[W:]), ("fut_valid", vis[W:]),
                         ("label", ci), ("motion_seed", ms), ("level", lv), ("person_height_px", hpx),
                         ("slant_range_m", slant)):
            out[key].append(val)
    return dropped


# ----------------------------------------------------------------- domain augmentation
# What differs between the procedural library and real people (issue 23): playback speed
# and timing jitter, turns, idle sway, arm-swing amplitude / phase and one-sided,
# smaller gestures. Each is applied with probability AUG_P to a view's 3-D keypoints.
AUG_P = 0.5
_ARMS = ((5, 7, 9), (6, 8, 10))  # shoulder, elbow, wrist per side


def domain_augment(rng: np.random.Generator, body: np.ndarray, start: int, n: int, fps: float) -> np.ndarray:
    """``n`` frames (n, 17, 3) of ``body`` (T, 17, 3) from about ``start``, with a random
    subset of: time warp (speed x0.75-1.35 with a slow +-8 % wobble), a turn (yaw rate up
    to 70 deg/s, ramped in), idle sway (1-4 cm at 0.2-0.5 Hz, a lean growing with height),
    arm amplitude x0.4-1.3 and a 0-6 frame phase lag per arm (one side only half the time)."""
    seg = time_warp(rng, body, start, n, fps) if rng.random() < AUG_P else body[start:start + n]
    if rng.random() < AUG_P:
        seg = turn(rng, seg, fps)
    if rng.random() < AUG_P:
        seg = sway(rng, seg, fps)
    if rng.random() < AUG_P:
        seg = arm_amplitude(rng, seg)
    return seg


def _interp_frames(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of (T, ...) at fractional frames ``t`` (clipped to the clip)."""
    t = np.clip(t, 0.0, x.shape[0] - 1.0)
    i = np.minimum(np.floor(t).astype(int), x.shape[0] - 2)
    u = (t - i).reshape((-1,) + (1,) * (x.ndim - 1))
    return x[i] * (1.0 - u) + x[i + 1] * u


def time_warp(rng: np.random.Generator, body: np.ndarray, start: int, n: int, fps: float) -> np.ndarray:
    """``n`` frames played at a random speed with a slow wobble (timing jitter), starting
    near ``start`` and kept inside the clip."""
    T = body.shape[0]
    speed = rng.uniform(0.75, 1.35)
    period = rng.uniform(1.0, 3.0) * fps
    rate = speed * (1.0 + 0.08 * np.sin(2 * math.pi * np.arange(n) / period + rng.uniform(0, 2 * math.pi)))
    t = np.concatenate([[0.0], np.cumsum(rate[:-1])])
    if t[-1] > T - 1:
        t *= (T - 1) / t[-1]
    t0 = min(float(start), T - 1 - t[-1])
    return _interp_frames(body, t + t0)


def turn(rng: np.random.Generator, seg: np.ndarray, fps: float) -> np.ndarray:
    """A change of direction: the body (and its path) yaws about its first hip centre at a
    rate ramped in from a random frame."""
    n = seg.shape[0]
    rate = math.radians(rng.uniform(-70, 70)) / fps
    t0 = rng.uniform(0, n)
    ramp = np.log1p(np.exp((np.arange(n) - t0) / 5.0)) * 5.0  # softplus: 0 then linear
    yaw = rate * ramp
    c, s = np.cos(yaw), np.sin(yaw)
    centre = seg[0, 11:13].mean(axis=0) * np.array([1.0, 1.0, 0.0])
    rel = seg - centre
    x = c[:, None] * rel[..., 0] - s[:, None] * rel[..., 1]
    y = s[:, None] * rel[..., 0] + c[:, None] * rel[..., 1]
    return np.stack([x, y, rel[..., 2]], axis=-1) + centre


def sway(rng: np.random.Generator, seg: np.ndarray, fps: float) -> np.ndarray:
    """Idle sway: a slow sideways / fore-aft drift of the whole body plus a lean that grows
    with height above the hips."""
    n = seg.shape[0]
    t = np.arange(n) / fps
    amp = rng.uniform(0.01, 0.04, 2)
    f = rng.uniform(0.2, 0.5, 2)
    ph = rng.uniform(0, 2 * math.pi, 2)
    d = np.stack([amp[i] * np.sin(2 * math.pi * f[i] * t + ph[i]) for i in range(2)], axis=-1)  # (n, 2)
    hip_z = seg[:, 11:13, 2].mean(axis=1, keepdims=True)
    lean = np.clip(seg[..., 2] - hip_z, 0.0, None) * rng.uniform(0.0, 0.06)  # up to ~3.4 deg
    out = seg.copy()
    out[..., :2] += d[:, None, :] * (1.0 + lean[..., None] / np.maximum(amp.max(), 1e-3))
    return out


def arm_amplitude(rng: np.random.Generator, seg: np.ndarray) -> np.ndarray:
    """Arm motion about its mean pose scaled by x0.4-1.3 and delayed by 0-6 frames, per
    arm (half the time one arm only); bone lengths are kept."""
    out = seg.copy()
    sides = [int(rng.integers(2))] if rng.random() < 0.5 else [0, 1]
    n = seg.shape[0]
    for side in sides:
        sh, el, wr = _ARMS[side]
        k = rng.uniform(0.4, 1.3)
        lag = int(rng.integers(0, 7))
        idx = np.clip(np.arange(n) - lag, 0, n - 1)
        for j, parent in ((el, sh), (wr, el)):
            rel = seg[idx, j] - seg[idx, sh]
            mean = rel.mean(axis=0)
            new = mean + k * (rel - mean)
            target = out[:, sh] + new
            bone = np.linalg.norm(seg[:, j] - seg[:, parent], axis=-1, keepdims=True)
            v = target - out[:, parent]
            out[:, j] = out[:, parent] + v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-6) * bone
    return out
