"""Shared test builders (moved out of the test modules, so no test imports another)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from rangebench import camera
from rangebench.runio import write_json_atomic
from rangebench.telemetry import poses_for_frames, quantize_sample, read_tlog
from rangebench.types import TelemetrySample

REF = camera.GeoReference(47.3769, 8.5417)
W, H = 640, 360


FPS = 12.0  # frames fall between the 30 Hz telemetry samples


# Characters standing on the ground north of the take-off point (ENU metres).
CHARACTERS = {1: (0.0, 45.0), 2: (6.0, 60.0), 3: (-8.0, 80.0)}


DETECTED = (1, 2)  # character 3 is never detected


def free_port() -> int:
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _udp_bound(port: int) -> bool:
    """Whether some socket is bound to 127.0.0.1:port (read from /proc, no probing bind)."""
    want = f"0100007F:{port:04X}"
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return False
    return any(ln.split()[1] == want for ln in lines)


def wait_bound(port: int, timeout_s: float = 30.0) -> None:
    t = time.monotonic()
    while time.monotonic() - t < timeout_s:
        if _udp_bound(port):
            return
        time.sleep(0.05)
    raise AssertionError(f"nothing bound 127.0.0.1:{port} within {timeout_s} s")


def flight(duration_s: float, dt: float = 1 / 30) -> list[TelemetrySample]:
    """Smooth, linear flight north-east climbing slowly, gimbal 40 deg down facing north."""
    out = []
    for i in range(int(round(duration_s / dt)) + 1):
        t = i * dt
        R = camera.camera_R_from_angles(0.0, math.radians(-40.0 + 0.5 * t), math.radians(2.0 * t))
        lat, lon, _ = camera.enu_to_geodetic([0.4 * t, 1.0 * t, 0.0], REF.lat_deg, REF.lon_deg)
        out.append(quantize_sample(TelemetrySample(
            t_s=t, lat_deg=float(lat), lon_deg=float(lon), rel_alt_m=30.0 + 0.2 * t, yaw_rad=math.radians(2.0 * t),
            gimbal_q_wxyz=tuple(camera.gimbal_quaternion_from_camera_R(R)))))
    return out


def make_run(folder: Path, tlog: Path, n_frames: int) -> Path:
    """A run folder per docs/run-folder.md: poses from the tlog, a tiny H.264 composite,
    ground truth for three characters, detections for two of them (track ids 1, 2)."""
    from rangebench.video import VideoWriter

    folder.mkdir(parents=True, exist_ok=True)
    cam = camera.intrinsics(W, H, hfov_deg=72)
    log = read_tlog(tlog)
    poses = poses_for_frames(log, n_frames, FPS, REF)
    t_s = np.arange(n_frames) / FPS
    write_json_atomic(folder / "camera.json", {**cam.to_dict(), "geo_ref": {"lat_deg": REF.lat_deg,
                                                                            "lon_deg": REF.lon_deg, "ground_alt_m": 0.0}})
    np.savez(folder / "poses.npz", R_world_from_cam=np.stack([p.R_world_from_cam for p in poses]),
             position_m=np.stack([p.position_m for p in poses]), t_s=t_s)
    with VideoWriter(folder / "composite.mp4", FPS, W, H) as vw:
        for i in range(n_frames):
            vw.write(np.full((H, W, 3), 90 + i % 50, np.uint8))
    images, anns, dets = [], [], []
    for i, pose in enumerate(poses):
        images.append({"id": i, "file_name": f"composite.mp4#{i}", "width": W, "height": H, "frame": i, "sequence": 0})
        for cid, (x, y) in CHARACTERS.items():
            foot = np.array([x, y, 0.0])
            pr = camera.project(cam, pose, foot[None])
            if not pr.visible[0]:
                continue
            u, v = pr.uv_px[0]
            h = float(camera.person_height_px(cam, pose, foot[None])[0])
            box = [u - 0.2 * h, v - h, 0.4 * h, h]
            kp = [0.0] * 51
            anns.append({"id": len(anns) + 1, "image_id": i, "category_id": 1, "bbox": box, "area": box[2] * box[3],
                         "iscrowd": 0, "keypoints": kp, "num_keypoints": 0, "character_id": cid, "sequence": 0,
                         "source": "avatar", "intent": "come to me",
                         "distance_m": float(camera.slant_range_m(pose, foot[None])[0]), "foot_px": [u, v]})
            if cid in DETECTED:
                k = np.zeros((17, 3))
                k[15] = k[16] = (u, v, 0.9)  # both ankles on the foot point
                k[:15, 2] = 0.8
                dets.append({"image_id": i, "category_id": 1, "bbox": box, "score": 0.9,
                             "keypoints": k.reshape(-1).tolist(), "track_id": cid, "provenance": "full"})
    write_json_atomic(folder / "ground_truth.json", {"images": images, "annotations": anns, "categories": [
        {"id": 1, "name": "person", "keypoints": [], "skeleton": []}]})
    write_json_atomic(folder / "detections.json", dets)
    write_json_atomic(folder / "metrics.json", {"rows": [{"sequence": 0, "character_id": 1, "intent": "come to me",
                                                          "intent_pred": "go away"}]})
    write_json_atomic(folder / "manifest.json", {"protocol": "park", "scene": "test", "seed": 0, "size": [W, H],
                                                 "fps": FPS, "n_frames": n_frames, "sequence_length": 120,
                                                 "sequences": [{"index": 0, "frame_start": 0, "frame_stop": n_frames}]})
    return folder

