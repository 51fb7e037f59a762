"""Core data types. Frozen dataclasses, validated on construction, units in field names.

Frames and conventions used everywhere in rangebench:

- World frame: local ENU (x east, y north, z up), metres, origin at the scene's
  reference point on the ground (z = 0 is the ground plane unless a scene says otherwise).
- Camera frame: OpenCV (x right, y down, z forward along the optical axis).
- ``CameraPose.R_world_from_cam`` maps camera-frame vectors to world; ``position_m`` is
  the camera centre in world metres.
- Angles from telemetry follow MAVLink: NED body frame, yaw 0 = north, clockwise
  positive; gimbal pitch -90 deg = looking straight down.
- Body / character frame: z up, the character faces +y (north) at yaw 0, feet on z = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

COCO_KEYPOINTS: tuple[str, ...] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
)
# COCO skeleton, 1-based as in the COCO annotation files.
COCO_SKELETON: tuple[tuple[int, int], ...] = (
    (16, 14), (14, 12), (17, 15), (15, 13), (12, 13), (6, 12), (7, 13), (6, 7), (6, 8),
    (7, 9), (8, 10), (9, 11), (2, 3), (1, 2), (1, 3), (2, 4), (3, 5), (4, 6), (5, 7),
)
# COCO OKS per-keypoint sigmas.
COCO_SIGMAS = np.array(
    [0.026, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072, 0.062, 0.062,
     0.107, 0.107, 0.087, 0.087, 0.089, 0.089]
)

# The paper's keypoint cut: a detected keypoint counts as visible when its confidence is
# > 0.5 (visible-keypoint counts, foot points). Intent normalisation keeps a keypoint at
# >= this value (``rangebench.intent.normalize``, part of the shipped model's input).
KPT_CONF_VISIBLE = 0.5

INTENTS: tuple[str, ...] = (
    "affection", "come to me", "dancing", "disapproval", "enthusiastic",
    "go away", "happy to see you", "laughing", "surprise", "we have a deal",
)
# "Not signalling": walking, standing, idling, looking around, shrugging, stretching.
# A motion or placement may carry it; classifiers that know it list it in their classes.
NONE_INTENT = "none"
CLASSES: tuple[str, ...] = INTENTS + (NONE_INTENT,)


def _as_array(name: str, value, shape: tuple, dtype=np.float64) -> np.ndarray:
    """Convert and check a shape; ``-1`` in ``shape`` matches any size."""
    arr = np.asarray(value, dtype=dtype)
    ok = arr.ndim == len(shape) and all(s == -1 or s == a for s, a in zip(shape, arr.shape))
    if not ok:
        want = "(" + ", ".join("n" if s == -1 else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must be {want}, got {tuple(arr.shape)}")
    return arr


@dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics with optional OpenCV distortion ``(k1, k2, p1, p2[, k3...])``."""

    fx: float
    fy: float
    cx: float
    cy: float
    width_px: int
    height_px: int
    distortion: tuple[float, ...] = ()

    def __post_init__(self):
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"fx and fy must be > 0, got fx={self.fx}, fy={self.fy}")
        if not (int(self.width_px) > 0 and int(self.height_px) > 0):
            raise ValueError(f"image size must be positive, got {self.width_px}x{self.height_px}")
        object.__setattr__(self, "width_px", int(self.width_px))
        object.__setattr__(self, "height_px", int(self.height_px))
        object.__setattr__(self, "distortion", tuple(float(d) for d in self.distortion))
        if len(self.distortion) not in (0, 4, 5, 8, 12, 14):
            raise ValueError(f"distortion must have 0, 4, 5, 8, 12 or 14 coefficients, got {len(self.distortion)}")

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def hfov_deg(self) -> float:
        return float(np.degrees(2 * np.arctan(self.width_px / (2 * self.fx))))

    @property
    def vfov_deg(self) -> float:
        return float(np.degrees(2 * np.arctan(self.height_px / (2 * self.fy))))

    def scaled(self, width_px: int, height_px: int) -> "CameraModel":
        """The same optics at another resolution (e.g. a 4K config rendered at 960x540)."""
        sx, sy = width_px / self.width_px, height_px / self.height_px
        return CameraModel(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy,
                           width_px, height_px, self.distortion)

    def to_dict(self) -> dict:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                "width_px": self.width_px, "height_px": self.height_px,
                "distortion": list(self.distortion)}

    @classmethod
    def from_dict(cls, d: dict) -> "CameraModel":
        return cls(d["fx"], d["fy"], d["cx"], d["cy"], d["width_px"], d["height_px"],
                   tuple(d.get("distortion", ())))


@dataclass(frozen=True)
class CameraPose:
    """World-from-camera rigid transform. ``R_world_from_cam`` (3, 3), ``position_m`` (3,)."""

    R_world_from_cam: np.ndarray
    position_m: np.ndarray

    def __post_init__(self):
        R = _as_array("R_world_from_cam", self.R_world_from_cam, (3, 3))
        p = _as_array("position_m", self.position_m, (3,))
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError("R_world_from_cam must be a rotation matrix")
        R.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "R_world_from_cam", R)
        object.__setattr__(self, "position_m", p)

    @property
    def R_cam_from_world(self) -> np.ndarray:
        return self.R_world_from_cam.T

    def world_to_cam(self, points_m: np.ndarray) -> np.ndarray:
        """World points (n, 3) -> camera-frame points (n, 3)."""
        return (np.asarray(points_m, float) - self.position_m) @ self.R_world_from_cam

    def to_dict(self) -> dict:
        return {"R_world_from_cam": self.R_world_from_cam.tolist(), "position_m": self.position_m.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "CameraPose":
        return cls(np.array(d["R_world_from_cam"]), np.array(d["position_m"]))


@dataclass(frozen=True)
class TelemetrySample:
    """One synchronised telemetry state.

    ``rel_alt_m``: height above the take-off point (or above terrain when the log has
    ALTITUDE.altitude_terrain / DISTANCE_SENSOR; then ``terrain_alt_m`` holds it).
    Vehicle attitude in radians (MAVLink ATTITUDE). ``gimbal_q_wxyz``: MAVLink
    GIMBAL_DEVICE_ATTITUDE_STATUS quaternion (NED); ``gimbal_yaw_in_earth_frame`` from
    its flags (False: yaw relative to the vehicle heading).
    """

    t_s: float
    lat_deg: float
    lon_deg: float
    rel_alt_m: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    gimbal_q_wxyz: tuple[float, float, float, float] | None = None
    gimbal_yaw_in_earth_frame: bool = True
    terrain_alt_m: float | None = None

    def __post_init__(self):
        for name in ("t_s", "lat_deg", "lon_deg", "rel_alt_m", "roll_rad", "pitch_rad", "yaw_rad"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if not -90 <= self.lat_deg <= 90 or not -180 <= self.lon_deg <= 180:
            raise ValueError(f"lat/lon out of range: {self.lat_deg}, {self.lon_deg}")
        if self.gimbal_q_wxyz is not None:
            q = np.asarray(self.gimbal_q_wxyz, float)
            if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) < 1e-6:
                raise ValueError(f"gimbal_q_wxyz must be 4 finite numbers, got {self.gimbal_q_wxyz}")
            object.__setattr__(self, "gimbal_q_wxyz", tuple(float(v) for v in q / np.linalg.norm(q)))

    def height_above_ground_m(self) -> float:
        return float(self.terrain_alt_m if self.terrain_alt_m is not None else self.rel_alt_m)


@dataclass(frozen=True)
class Motion:
    """SMPL-X-parameter motion. ``global_orient`` (T, 3) and ``body_pose`` (T, 21, 3)
    axis-angle, ``transl`` (T, 3) metres (SMPL-X frame: y up), ``betas`` (10,)."""

    global_orient: np.ndarray
    body_pose: np.ndarray
    transl: np.ndarray
    betas: np.ndarray
    fps: float
    intent: str | None = None
    name: str = ""

    def __post_init__(self):
        go = _as_array("global_orient", self.global_orient, (-1, 3))
        T = go.shape[0]
        bp = _as_array("body_pose", self.body_pose, (T, 21, 3))
        tr = _as_array("transl", self.transl, (T, 3))
        betas = np.asarray(self.betas, float).reshape(-1)
        if betas.size < 10:
            betas = np.pad(betas, (0, 10 - betas.size))
        if T < 1:
            raise ValueError("a motion needs at least one frame")
        if not self.fps > 0:
            raise ValueError(f"fps must be > 0, got {self.fps}")
        if self.intent is not None and self.intent not in CLASSES:
            raise ValueError(f"intent must be one of {', '.join(CLASSES)}; got {self.intent!r}")
        for name, arr in (("global_orient", go), ("body_pose", bp), ("transl", tr), ("betas", betas)):
            if not np.isfinite(arr).all():
                raise ValueError(f"{name} has non-finite values")
            arr.setflags(write=False)
        object.__setattr__(self, "global_orient", go)
        object.__setattr__(self, "body_pose", bp)
        object.__setattr__(self, "transl", tr)
        object.__setattr__(self, "betas", betas[:10] if betas.size == 10 else betas)
        object.__setattr__(self, "fps", float(self.fps))

    @property
    def n_frames(self) -> int:
        return int(self.global_orient.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.fps


# Result series, named for what the person's pixels are: a rendered 3D avatar, a cutout
# of a real person (camera pixels), a cutout of a rendered person, a cutout that does not
# say, or a real person in raw footage (the Resort protocol on a user's clip).
SERIES: tuple[str, ...] = ("avatar", "real cutout", "rendered cutout", "cutout", "real")
STATIC_NOTE = "static cutout (one photo repeated in every frame): no motion, so no intent; not scored for intent"


@dataclass(frozen=True)
class Placement:
    """One character placed in one sequence: where it stands and what it does."""

    character_id: int
    source: str  # "avatar" | "cutout": how it is drawn
    asset: str  # motion npz name or cutout folder name
    intent: str | None  # None only for a static cutout (one photo: no motion)
    anchor_world_m: tuple[float, float, float]
    yaw_rad: float
    sequence: int
    frame_start: int
    frame_stop: int  # exclusive
    height_m: float = 1.75
    # what the pixels are: "avatar", "real cutout" (camera pixels of a real person),
    # "rendered cutout", "cutout" (unstated); "" = "avatar" for avatars, "cutout" else
    series: str = ""
    static: bool = False  # a cutout of one photo, repeated in every frame
    source_view_elevation_deg: float | None = None  # the cutout source camera's look-down angle

    def __post_init__(self):
        if self.source not in ("avatar", "cutout"):
            raise ValueError(f"source must be 'avatar' or 'cutout', got {self.source!r}")
        if not (self.intent is None and self.static) and self.intent not in CLASSES:
            raise ValueError(f"intent must be one of {', '.join(CLASSES)}; got {self.intent!r}")
        if self.static and self.source != "cutout":
            raise ValueError("only a cutout can be static")
        series = self.series or ("avatar" if self.source == "avatar" else "cutout")
        if series not in SERIES:
            raise ValueError(f"series must be one of {', '.join(SERIES)}; got {series!r}")
        object.__setattr__(self, "series", series)
        if not self.frame_stop > self.frame_start >= 0:
            raise ValueError(f"frame span must satisfy 0 <= start < stop, got [{self.frame_start}, {self.frame_stop})")
        object.__setattr__(self, "anchor_world_m", tuple(float(v) for v in self.anchor_world_m))


@dataclass(frozen=True)
class PoseDetections:
    """Pose detections of one frame.

    ``xyxy_px`` (n, 4), ``score`` (n,), ``kpt_xy_px`` (n, 17, 2), ``kpt_conf`` (n, 17),
    ``track_id`` (n,) int, -1 when untracked; ``source`` (n,) provenance strings such
    as ``"tile:3"``, ``"tile:3+tile:4"`` or ``"full"``.
    """

    xyxy_px: np.ndarray
    score: np.ndarray
    kpt_xy_px: np.ndarray
    kpt_conf: np.ndarray
    track_id: np.ndarray | None = None
    source: tuple[str, ...] | None = None

    def __post_init__(self):
        xy = _as_array("xyxy_px", self.xyxy_px, (-1, 4))
        n = xy.shape[0]
        sc = _as_array("score", self.score, (n,))
        kp = _as_array("kpt_xy_px", self.kpt_xy_px, (n, 17, 2))
        kc = _as_array("kpt_conf", self.kpt_conf, (n, 17))
        tid = (np.full(n, -1, dtype=np.int64) if self.track_id is None
               else _as_array("track_id", self.track_id, (n,), dtype=np.int64))
        src = tuple(self.source) if self.source is not None else ("",) * n
        if len(src) != n:
            raise ValueError(f"source must have {n} entries, got {len(src)}")
        for arr in (xy, sc, kp, kc, tid):
            arr.setflags(write=False)
        object.__setattr__(self, "xyxy_px", xy)
        object.__setattr__(self, "score", sc)
        object.__setattr__(self, "kpt_xy_px", kp)
        object.__setattr__(self, "kpt_conf", kc)
        object.__setattr__(self, "track_id", tid)
        object.__setattr__(self, "source", src)

    def __len__(self) -> int:
        return int(self.xyxy_px.shape[0])

    @classmethod
    def empty(cls) -> "PoseDetections":
        return cls(np.zeros((0, 4)), np.zeros(0), np.zeros((0, 17, 2)), np.zeros((0, 17)))

    def shifted(self, dx: float, dy: float) -> "PoseDetections":
        """The same detections moved by (dx, dy) pixels (tile -> frame coordinates)."""
        d = np.array([dx, dy])
        return replace(self, xyxy_px=self.xyxy_px + np.tile(d, 2), kpt_xy_px=self.kpt_xy_px + d)

    def select(self, idx) -> "PoseDetections":
        """Subset by an index array or boolean mask."""
        idx = np.asarray(idx)
        if idx.dtype == bool:
            idx = np.flatnonzero(idx)
        return PoseDetections(self.xyxy_px[idx], self.score[idx], self.kpt_xy_px[idx],
                              self.kpt_conf[idx], self.track_id[idx],
                              tuple(self.source[i] for i in idx))

    def foot_px(self, kpt_conf_min: float = KPT_CONF_VISIBLE) -> np.ndarray:
        """Foot point of each detection (n, 2): the mean of its ankle keypoints with
        confidence > ``kpt_conf_min``, else the bottom centre of its box. Used for every
        distance computed from detections (eval's geometry, live replay)."""
        xy = np.stack([(self.xyxy_px[:, 0] + self.xyxy_px[:, 2]) / 2, self.xyxy_px[:, 3]], axis=1)
        ankles = [15, 16]
        ok = self.kpt_conf[:, ankles] > kpt_conf_min
        n_ok = ok.sum(axis=1)
        mean = (self.kpt_xy_px[:, ankles] * ok[..., None]).sum(axis=1) / np.maximum(n_ok, 1)[:, None]
        return np.where(n_ok[:, None] > 0, mean, xy)

    def with_track_ids(self, track_id) -> "PoseDetections":
        return replace(self, track_id=np.asarray(track_id, dtype=np.int64))

    @staticmethod
    def concat(items: "list[PoseDetections]") -> "PoseDetections":
        items = [d for d in items if len(d)]
        if not items:
            return PoseDetections.empty()
        return PoseDetections(
            np.concatenate([d.xyxy_px for d in items]), np.concatenate([d.score for d in items]),
            np.concatenate([d.kpt_xy_px for d in items]), np.concatenate([d.kpt_conf for d in items]),
            np.concatenate([d.track_id for d in items]), sum((d.source for d in items), ()))


@dataclass(frozen=True)
class GroundTruthInstance:
    """Ground truth of one character in one frame (mirrors one COCO annotation).

    ``kpt_xy_px`` (17, 2), ``kpt_vis`` (17,) COCO flags: 2 visible, 1 inside the image
    but occluded, 0 outside the image / not labelled.
    """

    frame: int
    character_id: int
    sequence: int
    source: str
    intent: str
    xyxy_px: tuple[float, float, float, float]
    kpt_xy_px: np.ndarray
    kpt_vis: np.ndarray
    foot_px: tuple[float, float]
    distance_m: float
    ground_range_m: float
    altitude_m: float
    pixel_height: float
    occluded_fraction: float = 0.0
    extra: dict = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "kpt_xy_px", _as_array("kpt_xy_px", self.kpt_xy_px, (17, 2)))
        object.__setattr__(self, "kpt_vis", _as_array("kpt_vis", self.kpt_vis, (17,), dtype=np.int64))
        x0, y0, x1, y1 = (float(v) for v in self.xyxy_px)
        if x1 < x0 or y1 < y0:
            raise ValueError(f"xyxy_px must have x1 >= x0 and y1 >= y0, got {self.xyxy_px}")
        object.__setattr__(self, "xyxy_px", (x0, y0, x1, y1))
