"""Camera geometry: intrinsics, poses from drone telemetry, pixel <-> ground, distances.

Conventions (see ``rangebench.types``): world ENU metres, camera OpenCV (x right,
y down, z forward), MAVLink angles (NED, yaw 0 = north, clockwise positive, gimbal
pitch -90 deg = nadir).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from rangebench.types import CameraModel, CameraPose, TelemetrySample

# Camera (OpenCV) axes expressed in the FRD body/gimbal frame: optical axis = forward.
R_BODY_FROM_CAM = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
# NED -> ENU (a symmetric permutation with a sign flip: its own inverse).
R_ENU_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

WGS84_A = 6378137.0
WGS84_F = 1 / 298.257223563
WGS84_E2 = WGS84_F * (2 - WGS84_F)


# ----------------------------------------------------------------------------- intrinsics

MAX_FRAME_SIDE_PX = 8192  # 8K (DCI 8192x4320, UHD 7680x4320): the largest frame rangebench makes
MAX_FRAME_PIXELS = 8192 * 4320


def frame_size_problem(width_px: int, height_px: int) -> str | None:
    """Why a frame size cannot be made (a 100000x100000 frame would need 28 GiB per RGB
    frame), or None when it is within 8K."""
    if width_px <= 0 or height_px <= 0:
        return f"expected a positive width and height, got {width_px}x{height_px}"
    if max(width_px, height_px) > MAX_FRAME_SIDE_PX or width_px * height_px > MAX_FRAME_PIXELS:
        return (f"{width_px}x{height_px} is larger than 8K (at most {MAX_FRAME_SIDE_PX} px a side and "
                f"{MAX_FRAME_PIXELS // 10**6} Mpx, e.g. 7680x4320)")
    return None


def hfov_from_dfov(dfov_deg: float, width_px: int, height_px: int) -> float:
    """Horizontal FOV of a square-pixel pinhole camera from its diagonal FOV."""
    diag = np.hypot(width_px, height_px)
    f = (diag / 2) / np.tan(np.radians(dfov_deg) / 2)
    return float(np.degrees(2 * np.arctan(width_px / (2 * f))))


def dfov_from_hfov(hfov_deg: float, width_px: int, height_px: int) -> float:
    """Diagonal FOV of a square-pixel pinhole camera from its horizontal FOV."""
    f = (width_px / 2) / np.tan(np.radians(hfov_deg) / 2)
    return float(np.degrees(2 * np.arctan(np.hypot(width_px, height_px) / (2 * f))))


def intrinsics(width_px: int, height_px: int, *, hfov_deg: float | None = None,
               dfov_deg: float | None = None, fx: float | None = None, fy: float | None = None,
               cx: float | None = None, cy: float | None = None,
               distortion: tuple[float, ...] = ()) -> CameraModel:
    """Build a ``CameraModel`` from explicit focal lengths or from one FOV.

    Exactly one of ``fx`` (with optional ``fy``), ``hfov_deg`` or ``dfov_deg``. The
    principal point defaults to the image centre.
    """
    given = [v is not None for v in (fx, hfov_deg, dfov_deg)]
    if sum(given) != 1:
        raise ValueError("give exactly one of fx, hfov_deg, dfov_deg")
    if dfov_deg is not None:
        if not 0 < dfov_deg < 180:
            raise ValueError(f"dfov_deg must be in (0, 180), got {dfov_deg}")
        hfov_deg = hfov_from_dfov(dfov_deg, width_px, height_px)
    if hfov_deg is not None:
        if not 0 < hfov_deg < 180:
            raise ValueError(f"hfov_deg must be in (0, 180), got {hfov_deg}")
        fx = (width_px / 2) / np.tan(np.radians(hfov_deg) / 2)
    fy = fx if fy is None else fy
    cx = width_px / 2 if cx is None else cx
    cy = height_px / 2 if cy is None else cy
    return CameraModel(float(fx), float(fy), float(cx), float(cy), width_px, height_px, tuple(distortion))


# ----------------------------------------------------------------------------- rotations

def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler_to_R(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """NED-from-body rotation of aerospace ZYX Euler angles (MAVLink ATTITUDE)."""
    return rot_z(yaw_rad) @ rot_y(pitch_rad) @ rot_x(roll_rad)


def R_to_euler(R: np.ndarray) -> tuple[float, float, float]:
    """Inverse of ``euler_to_R``: (roll, pitch, yaw) in radians."""
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    if abs(R[2, 0]) < 1 - 1e-9:
        roll = float(np.arctan2(R[2, 1], R[2, 2]))
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    else:  # gimbal lock (nadir): put everything into yaw
        roll = 0.0
        yaw = float(np.arctan2(-R[0, 1], R[1, 1]))
    return roll, pitch, yaw


def quat_to_R(q_wxyz) -> np.ndarray:
    w, x, y, z = np.asarray(q_wxyz, float) / np.linalg.norm(q_wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def R_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z) with w >= 0."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def quat_slerp(q0, q1, u: float) -> np.ndarray:
    """Spherical interpolation between unit quaternions (w, x, y, z), u in [0, 1]."""
    q0 = np.asarray(q0, float) / np.linalg.norm(q0)
    q1 = np.asarray(q1, float) / np.linalg.norm(q1)
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + u * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(d)
    return (np.sin((1 - u) * th) * q0 + np.sin(u * th) * q1) / np.sin(th)


# ----------------------------------------------------------------------------- geodesy

def _geodetic_to_ecef(lat_deg, lon_deg, h_m):
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = WGS84_A / np.sqrt(1 - WGS84_E2 * np.sin(lat) ** 2)
    return np.stack([(n + h_m) * np.cos(lat) * np.cos(lon), (n + h_m) * np.cos(lat) * np.sin(lon),
                     (n * (1 - WGS84_E2) + h_m) * np.sin(lat)], axis=-1)


def _R_enu_from_ecef(lat_deg, lon_deg):
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl, sp, cp = np.sin(lon), np.cos(lon), np.sin(lat), np.cos(lat)
    return np.array([[-sl, cl, 0], [-sp * cl, -sp * sl, cp], [cp * cl, cp * sl, sp]])


def geodetic_to_enu(lat_deg, lon_deg, h_m, ref_lat_deg: float, ref_lon_deg: float, ref_h_m: float = 0.0) -> np.ndarray:
    """WGS84 lat/lon/height -> local ENU metres around a reference point. Returns (..., 3)."""
    d = _geodetic_to_ecef(np.asarray(lat_deg, float), np.asarray(lon_deg, float), np.asarray(h_m, float)) \
        - _geodetic_to_ecef(ref_lat_deg, ref_lon_deg, ref_h_m)
    return d @ _R_enu_from_ecef(ref_lat_deg, ref_lon_deg).T


def enu_to_geodetic(enu_m, ref_lat_deg: float, ref_lon_deg: float, ref_h_m: float = 0.0) -> np.ndarray:
    """Inverse of ``geodetic_to_enu``: (..., 3) ENU -> (..., 3) lat_deg, lon_deg, h_m."""
    ecef = np.asarray(enu_m, float) @ _R_enu_from_ecef(ref_lat_deg, ref_lon_deg) \
        + _geodetic_to_ecef(ref_lat_deg, ref_lon_deg, ref_h_m)
    x, y, z = ecef[..., 0], ecef[..., 1], ecef[..., 2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    lat = np.arctan2(z, p * (1 - WGS84_E2))
    for _ in range(8):  # Bowring-style fixed point; converges to < 1e-12 rad in a few steps
        n = WGS84_A / np.sqrt(1 - WGS84_E2 * np.sin(lat) ** 2)
        h = p / np.cos(lat) - n
        lat = np.arctan2(z, p * (1 - WGS84_E2 * n / (n + h)))
    n = WGS84_A / np.sqrt(1 - WGS84_E2 * np.sin(lat) ** 2)
    h = p / np.cos(lat) - n
    return np.stack([np.degrees(lat), np.degrees(lon), h], axis=-1)


# ----------------------------------------------------------------------------- poses

def camera_R_from_angles(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """World(ENU)-from-camera rotation of a camera whose optical axis has the given
    MAVLink-style attitude (e.g. gimbal roll/pitch/yaw in the earth frame)."""
    return R_ENU_FROM_NED @ euler_to_R(roll_rad, pitch_rad, yaw_rad) @ R_BODY_FROM_CAM


def gimbal_quaternion_from_camera_R(R_world_from_cam: np.ndarray) -> np.ndarray:
    """Earth-frame (NED) gimbal quaternion (w, x, y, z) that gives this camera rotation."""
    R_ned_from_gimbal = R_ENU_FROM_NED @ R_world_from_cam @ R_BODY_FROM_CAM.T
    return R_to_quat(R_ned_from_gimbal)


def camera_pose(position_m, roll_rad: float = 0.0, pitch_rad: float = -np.pi / 2, yaw_rad: float = 0.0) -> CameraPose:
    """Pose of a camera at ``position_m`` (ENU) looking with the given attitude.

    ``camera_pose([0, 0, 40], pitch_rad=radians(-45))`` looks north, 45 deg down.
    """
    return CameraPose(camera_R_from_angles(roll_rad, pitch_rad, yaw_rad), np.asarray(position_m, float))


@dataclass(frozen=True)
class GeoReference:
    """Local ENU origin: a point on the ground (height of the ground at the origin)."""

    lat_deg: float
    lon_deg: float
    ground_alt_m: float = 0.0


def pose_from_telemetry(sample: TelemetrySample, ref: GeoReference,
                        mount_pitch_rad: float = -np.pi / 2) -> CameraPose:
    """Camera pose from one synchronised telemetry sample.

    Position: lat/lon -> ENU around ``ref``; height = ``sample.height_above_ground_m()``.
    Orientation: the gimbal quaternion when present (yaw in earth frame, or composed
    with the vehicle heading when the gimbal reports yaw in the vehicle frame); without
    a gimbal, a camera fixed to the airframe, pitched by ``mount_pitch_rad``.
    """
    enu = geodetic_to_enu(sample.lat_deg, sample.lon_deg, 0.0, ref.lat_deg, ref.lon_deg, 0.0)
    # geodetic_to_enu at h=0 gives a few mm of earth-curvature drop over a scene; the
    # height is taken from the altitude sensor, not from the ellipsoid.
    position = np.array([enu[0], enu[1], sample.height_above_ground_m()])
    if sample.gimbal_q_wxyz is not None:
        R_ned_from_gimbal = quat_to_R(sample.gimbal_q_wxyz)
        if not sample.gimbal_yaw_in_earth_frame:
            R_ned_from_gimbal = rot_z(sample.yaw_rad) @ R_ned_from_gimbal
    else:
        R_ned_from_gimbal = euler_to_R(sample.roll_rad, sample.pitch_rad, sample.yaw_rad) @ rot_y(mount_pitch_rad)
    R = R_ENU_FROM_NED @ R_ned_from_gimbal @ R_BODY_FROM_CAM
    return CameraPose(R, position)


# ----------------------------------------------------------------------------- projection

def pixel_rays(cam: CameraModel, pose: CameraPose, uv_px) -> np.ndarray:
    """Unit world-frame ray directions (n, 3) through pixels ``uv_px`` (n, 2)."""
    uv = np.atleast_2d(np.asarray(uv_px, float))
    if cam.distortion:
        import cv2

        # The default undistortPoints stops after 5 iterations (~1e-2 px off for wide
        # lenses); iterate to convergence so pixel -> ground -> pixel round-trips.
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        norm = cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, np.array(cam.distortion), None, None, None,
                                   crit).reshape(-1, 2)
    else:
        norm = np.stack([(uv[:, 0] - cam.cx) / cam.fx, (uv[:, 1] - cam.cy) / cam.fy], axis=1)
    d_cam = np.concatenate([norm, np.ones((len(norm), 1))], axis=1)
    d = d_cam @ pose.R_world_from_cam.T
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@dataclass(frozen=True)
class GroundHit:
    """Pixel rays cast onto the ground plane. Arrays of length n; NaN where a ray misses
    (points at or above the horizon)."""

    point_m: np.ndarray  # (n, 3)
    slant_range_m: np.ndarray  # (n,)
    ground_range_m: np.ndarray  # (n,) horizontal distance from the point under the camera
    hit: np.ndarray  # (n,) bool


def pixel_to_ground(cam: CameraModel, pose: CameraPose, uv_px, ground_z_m: float = 0.0) -> GroundHit:
    """Cast pixels onto the plane z = ``ground_z_m``."""
    d = pixel_rays(cam, pose, uv_px)
    o = pose.position_m
    dz = d[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ground_z_m - o[2]) / dz
    hit = (dz < -1e-12) & (t > 0) & np.isfinite(t)
    t = np.where(hit, t, np.nan)
    p = o + d * t[:, None]
    ground = np.hypot(p[:, 0] - o[0], p[:, 1] - o[1])
    return GroundHit(p, t, ground, hit)


@dataclass(frozen=True)
class Projection:
    """World points projected into an image: ``uv_px`` (n, 2), ``depth_m`` (n,) along the
    optical axis, ``in_front`` and ``in_image`` (n,) bool."""

    uv_px: np.ndarray
    depth_m: np.ndarray
    in_front: np.ndarray
    in_image: np.ndarray

    @property
    def visible(self) -> np.ndarray:
        return self.in_front & self.in_image


def project(cam: CameraModel, pose: CameraPose, points_m) -> Projection:
    """Project world points (n, 3) into the image."""
    pts = np.atleast_2d(np.asarray(points_m, float))
    pc = pose.world_to_cam(pts)
    z = pc[:, 2]
    in_front = z > 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = pc[:, 0] / z, pc[:, 1] / z
    if cam.distortion:
        import cv2

        rvec, _ = cv2.Rodrigues(pose.R_cam_from_world)
        tvec = -pose.R_cam_from_world @ pose.position_m
        safe = np.where(in_front[:, None], pts, pose.position_m + pose.R_world_from_cam[:, 2])
        uv, _ = cv2.projectPoints(safe.reshape(-1, 1, 3), rvec, tvec, cam.K, np.array(cam.distortion))
        uv = uv.reshape(-1, 2)
    else:
        uv = np.stack([cam.fx * x + cam.cx, cam.fy * y + cam.cy], axis=1)
    uv = np.where(in_front[:, None], uv, np.nan)
    in_image = in_front & (uv[:, 0] >= 0) & (uv[:, 0] < cam.width_px) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.height_px)
    return Projection(uv, z, in_front, in_image)


def person_height_px(cam: CameraModel, pose: CameraPose, ground_points_m, height_m: float = 1.75) -> np.ndarray:
    """Expected image height (px) of a standing person of ``height_m`` at ground points
    (n, 2|3): the distance between the projected foot and head-top points. NaN when
    either point is behind the camera."""
    g = np.atleast_2d(np.asarray(ground_points_m, float))
    if g.shape[1] == 2:
        g = np.concatenate([g, np.zeros((len(g), 1))], axis=1)
    head = g + np.array([0.0, 0.0, height_m])
    pf, ph = project(cam, pose, g), project(cam, pose, head)
    h = np.linalg.norm(pf.uv_px - ph.uv_px, axis=1)
    return np.where(pf.in_front & ph.in_front, h, np.nan)


def slant_range_m(pose: CameraPose, points_m) -> np.ndarray:
    """Euclidean distance camera centre -> points (n, 3)."""
    return np.linalg.norm(np.atleast_2d(np.asarray(points_m, float)) - pose.position_m, axis=1)


def ground_point_at_slant_range(pose: CameraPose, slant_m: float, azimuth_dir_xy=None, ground_z_m: float = 0.0):
    """Ground point at a given slant range along the camera's horizontal heading (or a
    given horizontal direction). None when the range is shorter than the height."""
    h = pose.position_m[2] - ground_z_m
    if slant_m < h:
        return None
    fwd = pose.R_world_from_cam[:, 2][:2] if azimuth_dir_xy is None else np.asarray(azimuth_dir_xy, float)
    n = np.linalg.norm(fwd)
    fwd = np.array([0.0, 1.0]) if n < 1e-9 else fwd / n
    gr = np.sqrt(slant_m ** 2 - h ** 2)
    xy = pose.position_m[:2] + fwd * gr
    return np.array([xy[0], xy[1], ground_z_m])


@dataclass(frozen=True)
class RowHeights:
    """Per image row (arrays of length H), over the sampled columns of that row: the
    expected image height (px) of a standing person whose feet are on the ground there
    (``height_px`` the median over columns, ``height_min_px`` / ``height_max_px``) and the
    slant range (m) to that ground point (``range_m``, ``range_min_m``, ``range_max_m``).
    NaN where no sampled column sees the ground (at or above the horizon);
    ``ground_hit`` (H,) is True where at least one does."""

    height_px: np.ndarray
    height_min_px: np.ndarray
    height_max_px: np.ndarray
    range_m: np.ndarray
    range_min_m: np.ndarray
    range_max_m: np.ndarray
    ground_hit: np.ndarray


def person_height_per_row(cam: CameraModel, pose: CameraPose, height_m: float = 1.75, ground_z_m: float = 0.0,
                          n_columns: int = 5) -> RowHeights:
    """Expected pixel height of a standing ``height_m`` person with feet on the plane
    z = ``ground_z_m`` at each image row, sampled at ``n_columns`` columns evenly across
    the image (a rolled camera's rows are not at one range). Pure geometry: each row's
    pixel centres are cast onto the ground and ``person_height_px`` projects feet and
    head top."""
    H, W = cam.height_px, cam.width_px
    n = max(1, int(n_columns))
    us = np.linspace(0.5, W - 0.5, n) if n > 1 else np.array([cam.cx])
    uv = np.stack(np.meshgrid(us, np.arange(H) + 0.5), axis=-1).reshape(-1, 2)  # row-major (H * n, 2)
    hit = pixel_to_ground(cam, pose, uv, ground_z_m)
    h = np.full(len(uv), np.nan)
    if hit.hit.any():
        h[hit.hit] = person_height_px(cam, pose, hit.point_m[hit.hit], height_m)
    h = h.reshape(H, n)
    r = np.where(hit.hit, hit.slant_range_m, np.nan).reshape(H, n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # rows with no ground stay NaN
        return RowHeights(np.nanmedian(h, axis=1), np.nanmin(h, axis=1), np.nanmax(h, axis=1),
                          np.nanmedian(r, axis=1), np.nanmin(r, axis=1), np.nanmax(r, axis=1),
                          np.isfinite(h).any(axis=1))
