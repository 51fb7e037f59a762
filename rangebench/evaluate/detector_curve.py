"""``rangebench detector-curve``: measure a pose model's detection probability (and
visible keypoints) against person pixel height at 1x.

Avatars (each body, several intents and yaws, a random motion frame) are rendered from
an oblique drone-like view at person heights from ~15 to ~400 px, given the footage look
(blur, noise) and composited at the centre of a model-sized crop of the scene's own
ground (its rendered footage); the model runs on that crop at its input size, so one
crop pixel is one model pixel (1x). A sample is detected when a detection overlaps the
avatar's box at IoU >= 0.3 (the eval's matching rule). The fit and the JSON format are
``detect.curve``'s.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import numpy as np

from rangebench.evaluate.matching import IOU_MATCH, KPT_CONF_VISIBLE

DEFAULT_INTENTS = ("come to me", "go away", "dancing")
DEFAULT_BODIES = ("anny", "mannequin")
DEFAULT_YAWS_DEG = (0.0, 90.0, 200.0)


def scene_ground_crops(scene: str, side_px: int, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``n`` crops (side, side, 3) of the ground in the first frame of a scene's rendered
    footage (its lower half, where the ground is near and detailed)."""
    from rangebench.errors import RangebenchError
    from rangebench.scenes import load_scene_config, open_scene
    from rangebench.scenes.catalog import is_rendered
    from rangebench.scenes.footage import ProceduralFootage, footage_root

    try:
        fs = open_scene(scene, render=False, progress=False)
    except RangebenchError:
        cfg = load_scene_config(scene)
        done = [ProceduralFootage(cfg, p) for p in sorted((footage_root() / cfg.name).glob("*"))
                if p.is_dir() and is_rendered(p)]
        if not done:
            raise
        fs = max(done, key=lambda f: f.camera.width_px * f.camera.height_px)  # the most detailed render
    _, frame = next(fs.frames(0, 1))
    h, w = frame.shape[:2]
    if h < 2 * side_px or w < side_px:
        raise RangebenchError(f"scene {scene}: its rendered footage is {w}x{h}, too small for {side_px} px crops "
                              f"of its lower half (render it at full size: rangebench scenes render {scene})")
    out = []
    for _ in range(n):
        y = int(rng.integers(h // 2, max(h // 2 + 1, h - side_px)))
        x = int(rng.integers(0, max(1, w - side_px)))
        out.append(np.ascontiguousarray(frame[y:y + side_px, x:x + side_px]))
    return out


def _sample_view(height_px: float, side_px: int, hfov_deg: float = 50.0, pitch_deg: float = -20.0):
    """Camera and pose that see a 1.75 m person at the origin about ``height_px`` tall
    at the image centre, from ``pitch_deg`` above."""
    from rangebench import camera as geo

    cam = geo.intrinsics(side_px, side_px, hfov_deg=hfov_deg)
    pitch = math.radians(pitch_deg)
    d = cam.fy * 1.75 * math.cos(pitch) / height_px  # first-order slant range for that height
    pos = [0.0, -d * math.cos(pitch), 0.9 + d * math.sin(-pitch)]
    return cam, geo.camera_pose(pos, pitch_rad=pitch)


def measure_samples(detector, backgrounds: list[np.ndarray], heights_px, *, bodies=DEFAULT_BODIES,
                    intents=DEFAULT_INTENTS, yaws_deg=DEFAULT_YAWS_DEG, seed: int = 0,
                    look=None, advance: Callable[[], None] | None = None) -> list[dict]:
    """One row per (body, intent, yaw, target height): ``height_px`` (the rendered
    person's measured box height), ``detected``, ``n_keypoints`` (> 0.5 of the matched
    detection, 0 when missed), ``iou``, ``body``, ``intent``, ``yaw_deg``."""
    from rangebench.bodies import generate_motion, get_body
    from rangebench.bodies.rendering import render_character
    from rangebench.boxes import box_iou
    from rangebench.place.blend import FootageLook, look_like_footage
    from rangebench.render import Light, Renderer

    rng = np.random.default_rng(seed)
    side = backgrounds[0].shape[0]
    look = look or FootageLook()
    light = Light(direction_world=(0.4, 0.6, -0.7))
    rows = []
    with Renderer() as r:
        for body in bodies:
            for k, intent in enumerate(intents):
                posed = get_body(body).pose(generate_motion(intent, seed + k, n_frames=60, fps=30.0), height_m=1.75,
                                            palette_seed=seed + k)
                for yaw in yaws_deg:
                    for h_target in heights_px:
                        cam, pose = _sample_view(float(h_target), side)
                        t = int(rng.integers(0, posed.n_frames))
                        got = render_character(r, posed, t, [0.0, 0.0, 0.0], math.radians(yaw), cam, pose, light)
                        if advance:
                            advance()
                        if got is None:
                            continue
                        res = got[0]
                        x0, y0, vw, vh = res.viewport
                        alpha = res.rgba[..., 3].astype(np.float32) / 255.0
                        ys, xs = np.nonzero(alpha > 0.5)
                        if len(ys) == 0:
                            continue
                        box = np.array([x0 + xs.min(), y0 + ys.min(), x0 + xs.max() + 1, y0 + ys.max() + 1], float)
                        rgb, a = look_like_footage(res.rgba[..., :3], alpha, look, rng)
                        img = backgrounds[int(rng.integers(0, len(backgrounds)))].astype(np.float32)
                        sub = img[y0:y0 + vh, x0:x0 + vw]
                        img[y0:y0 + vh, x0:x0 + vw] = rgb * a[..., None] + sub * (1 - a[..., None])
                        img = np.clip(img + 0.5, 0, 255).astype(np.uint8)
                        dets = detector.predict([img], side)[0]
                        iou = box_iou(box[None], dets.xyxy_px) if len(dets) else np.zeros(0)
                        j = int(np.argmax(iou)) if len(iou) else -1
                        hit = j >= 0 and iou[j] >= IOU_MATCH
                        rows.append({"height_px": round(float(box[3] - box[1]), 2), "detected": bool(hit),
                                     "n_keypoints": int((dets.kpt_conf[j] > KPT_CONF_VISIBLE).sum()) if hit else 0,
                                     "iou": round(float(iou[j]), 4) if j >= 0 else 0.0, "body": body,
                                     "intent": intent, "yaw_deg": float(yaw)})
    return rows


def detector_curve(detector, *, scene: str = "park", n_heights: int = 20, min_px: float = 15.0,
                   max_px: float = 350.0, bodies=DEFAULT_BODIES, intents=DEFAULT_INTENTS,
                   yaws_deg=DEFAULT_YAWS_DEG, seed: int = 0, backgrounds: list[np.ndarray] | None = None,
                   show_progress: bool = True) -> dict:
    """Measure and fit the curve of a loaded detector (``detect.load_detector``); returns
    the ``detect.curve`` document (not yet written). Progress through ``rangebench.progress``."""
    from rangebench import progress
    from rangebench.detect.curve import curve_document, model_sha256

    side = detector.cfg.imgsz
    rng = np.random.default_rng(seed + 1)
    look = None
    if backgrounds is None:
        backgrounds = scene_ground_crops(scene, side, 8, rng)
        try:
            from rangebench.place.blend import FootageLook
            from rangebench.scenes import open_scene

            look = FootageLook.from_stats(open_scene(scene, render=False, progress=False).color_stats())
        except Exception:  # noqa: BLE001  (the look is a refinement; defaults when the scene has none)
            look = None
    heights = np.geomspace(min_px, max_px, n_heights)
    total = len(bodies) * len(intents) * len(yaws_deg) * len(heights)
    with progress.task("detector curve", total, unit="avatars", enabled=show_progress) as bar:
        rows = measure_samples(detector, backgrounds, heights, bodies=bodies, intents=intents, yaws_deg=yaws_deg,
                               seed=seed, look=look, advance=bar.advance)
    weights = detector.weights_path
    how = (f"rangebench detector-curve: {len(bodies)} bodies ({', '.join(bodies)}) x {len(intents)} intents x "
           f"{len(yaws_deg)} yaws x {n_heights} heights {min_px:g}-{max_px:g} px, rendered at 20 deg down onto "
           f"{'the ' + scene + ' ground' if scene else 'given backgrounds'}, model at {side} px on a {side} px crop "
           f"(1x), detected = IoU >= {IOU_MATCH} with the avatar box, seed {seed}")
    edges = np.geomspace(min_px * 0.9, max_px * 1.1, min(n_heights, 16) + 1)
    return curve_document(rows, model=weights.name, model_sha256=model_sha256(weights), backend=detector.format,
                          imgsz=side, bin_edges_px=edges, how=how)


def curve_figure(doc: dict, path: Path) -> Path:
    """Detection rate and visible keypoints vs person height, with the fit and band."""
    from rangebench.viz.curve_figure import detector_curve_figure

    return detector_curve_figure(doc, path)
