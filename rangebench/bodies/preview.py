"""Look at a motion: render it on a body into an H.264 clip (also the source of the
project's own rendered cutouts)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rangebench import progress
from rangebench.types import Motion


def background(width: int, height: int, seed: int = 0, horizon: float = 0.45, path: bool = True) -> np.ndarray:
    """A static outdoor-looking backdrop (H, W, 3) uint8: sky gradient over a textured
    grass ground (with a paved path across it when ``path``), seeded."""
    import cv2

    rng = np.random.default_rng(seed)
    horizon = float(np.clip(horizon, 1e-3, 1 - 1e-3))
    y = np.linspace(0, 1, height)[:, None, None]
    sky = (1 - y / horizon) * np.array([120, 170, 230]) + (y / horizon) * np.array([200, 220, 240])
    noise = cv2.GaussianBlur(rng.normal(0, 1, (height, width)).astype(np.float32), (0, 0), 3)[..., None]
    g = (y - horizon) / (1 - horizon)
    ground = np.array([88, 120, 60]) * (0.8 + 0.3 * g) + 18 * noise
    img = np.where(y < horizon, sky, ground)
    # a paved path across the ground
    x = np.linspace(-1, 1, width)[None, :, None]
    paved = (np.abs(x - 0.15 * (y - horizon)) < 0.12 + 0.5 * g) & (y > horizon) & path
    img = np.where(paved, np.array([150, 145, 135]) + 10 * noise, img)
    return np.clip(img, 0, 255).astype(np.uint8)


def render_clip(motion: Motion, out: str | Path, *, body: str = "anny", width_px: int = 480, height_px: int = 480,
                distance_m: float = 4.5, cam_height_m: float = 1.5, yaw_rad: float = math.radians(200),
                hfov_deg: float = 45.0, height_m: float = 1.75, seed: int = 0, plate_out: str | Path | None = None,
                path: bool = True, show_progress: bool = True) -> dict:
    """Render ``motion`` on ``body`` seen from a static camera ``distance_m`` away into
    an H.264 mp4 over a static backdrop (``plate_out``: also write the backdrop alone as
    a PNG, the clean plate for background subtraction). Returns ``{"out", "n_frames", "size", "body",
    "person_px"}`` (``person_px``: median person height in pixels)."""
    from rangebench import camera
    from rangebench.bodies import get_body
    from rangebench.bodies.rendering import render_character
    from rangebench.render import Light, Renderer
    from rangebench.video import VideoWriter

    posed = get_body(body).pose(motion, height_m=height_m, palette_seed=seed)
    cam = camera.intrinsics(width_px, height_px, hfov_deg=hfov_deg)
    pitch = -math.atan2(cam_height_m - 0.9, distance_m)
    pose = camera.camera_pose([0.0, -distance_m, cam_height_m], pitch_rad=pitch)
    bg = background(width_px, height_px, seed, horizon=float(np.clip(0.5 + 0.5 * pitch, 0.05, 0.9)), path=path)
    light = Light(direction_world=(0.4, 0.6, -0.7))
    if plate_out is not None:
        import cv2

        cv2.imwrite(str(plate_out), bg[..., ::-1])
    heights = []
    with Renderer() as r, VideoWriter(out, motion.fps, width_px, height_px, crf=18) as w, \
            progress.task(f"render {Path(out).name}", posed.n_frames, enabled=show_progress) as bar:
        for t in range(posed.n_frames):
            frame = bg.copy()
            got = render_character(r, posed, t, [0.0, 0.0, 0.0], yaw_rad, cam, pose, light)
            if got is not None:
                res = got[0]
                x0, y0, vw, vh = res.viewport
                a = res.rgba[..., 3:4].astype(np.float32) / 255.0
                sub = frame[y0:y0 + vh, x0:x0 + vw].astype(np.float32)
                frame[y0:y0 + vh, x0:x0 + vw] = (res.rgba[..., :3] * a + sub * (1 - a) + 0.5).astype(np.uint8)
                ys = np.flatnonzero(res.rgba[..., 3].any(1))
                heights.append(float(ys[-1] - ys[0] + 1))
            w.write(frame)
            bar.advance()
    return {"out": str(out), "n_frames": posed.n_frames, "size": [width_px, height_px], "body": body,
            "person_px": float(np.median(heights)) if heights else 0.0}


def render_preview(motion_path: str | Path, out: str | Path, *, body: str = "anny", size_px: int = 480) -> dict:
    """``rangebench avatars preview``: a motion file on a body, three-quarter view."""
    from rangebench.bodies.motions import load_motion

    m = load_motion(motion_path)
    r = render_clip(m, out, body=body, width_px=size_px, height_px=size_px)
    r.update(motion=str(motion_path), intent=m.intent, fps=m.fps)
    return r
