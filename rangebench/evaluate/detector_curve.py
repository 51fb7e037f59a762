"""``rangebench detector-curve``: measure a pose model's detection probability (and
visible keypoints) against person pixel height at 1x.

Avatars (each body, several intents and yaws, a random motion frame) are rendered from
an oblique drone-like view at person heights from ~15 to ~400 px, given the footage look
(blur, noise) and composited at the centre of a model-sized crop of the scene's own
ground (its rendered footage); the model runs on that crop at its input size, so one
crop pixel is one model pixel (1x). Person cutouts (the shipped real people) are a
second kind of sample: resized to the same heights and pasted on the same grounds.
Several models can be measured on the very same images (``detector_curves``). A
sample is detected when a detection overlaps the person's box at IoU >= 0.3 (the eval's
matching rule). The fit and the JSON format are ``detect.curve``'s.
"""

from __future__ import annotations

import itertools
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


def avatar_samples(backgrounds: list[np.ndarray], heights_px, *, bodies=DEFAULT_BODIES, intents=DEFAULT_INTENTS,
                   yaws_deg=DEFAULT_YAWS_DEG, seed: int = 0, look=None, advance: Callable[[], None] | None = None):
    """Yield ``(image (side, side, 3) uint8, box xyxy (4,), row)`` per (body, intent, yaw,
    target height): a rendered avatar composited on a background crop; ``row`` holds
    ``kind`` "avatar", ``body``, ``intent``, ``yaw_deg``."""
    from rangebench.bodies import generate_motion, get_body
    from rangebench.bodies.rendering import render_character
    from rangebench.place.blend import FootageLook
    from rangebench.render import Light, Renderer

    rng = np.random.default_rng(seed)
    side = backgrounds[0].shape[0]
    look = look or FootageLook()
    light = Light(direction_world=(0.4, 0.6, -0.7))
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
                        img = _composite(backgrounds, res.rgba[..., :3], alpha, x0, y0, look, rng)
                        yield img, box, {"kind": "avatar", "body": body, "intent": intent, "yaw_deg": float(yaw)}


def _composite(backgrounds, rgb, alpha, x0: int, y0: int, look, rng) -> np.ndarray:
    """A character layer (straight ``rgb`` (h, w, 3), ``alpha`` (h, w) in [0, 1]) given the
    footage look and blended at (x0, y0) onto a random background."""
    from rangebench.place.blend import look_like_footage

    c, a = look_like_footage(rgb, alpha, look, rng)
    img = backgrounds[int(rng.integers(0, len(backgrounds)))].astype(np.float32)
    h, w = a.shape
    sub = img[y0:y0 + h, x0:x0 + w]
    img[y0:y0 + h, x0:x0 + w] = c * a[..., None] + sub * (1 - a[..., None])
    return np.clip(img + 0.5, 0, 255).astype(np.uint8)


def cutout_samples(backgrounds: list[np.ndarray], heights_px, cutouts, *, repeats: int = 3, seed: int = 0,
                   look=None, advance: Callable[[], None] | None = None):
    """Yield ``(image, box, row)`` for each cutout (``bodies.cutout.Cutout``, its first
    frame), target height and repeat: the cutout resized so that its person (alpha > 0.5)
    is that tall, given the footage look, pasted near the centre of a background crop;
    ``row`` holds ``kind`` (the cutout's series, e.g. "real cutout") and ``cutout``."""
    import cv2

    from rangebench.place.blend import FootageLook

    rng = np.random.default_rng(seed + 7)
    side = backgrounds[0].shape[0]
    look = look or FootageLook()
    for c in cutouts:
        rgba = np.asarray(c.frames_rgba[0])
        ys, xs = np.nonzero(rgba[..., 3] > 127)
        person_h = float(ys.max() + 1 - ys.min())
        for h_target in heights_px:
            s = float(h_target) / person_h
            w, h = max(1, round(rgba.shape[1] * s)), max(1, round(rgba.shape[0] * s))
            for _ in range(repeats):
                if advance:
                    advance()
                if w > side or h > side:
                    continue
                layer = cv2.resize(rgba, (w, h), interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
                alpha = layer[..., 3].astype(np.float32) / 255.0
                ys, xs = np.nonzero(alpha > 0.5)
                if len(ys) == 0:
                    continue
                x0 = int(np.clip(side / 2 - w / 2 + rng.integers(-side // 8, side // 8 + 1), 0, side - w))
                y0 = int(np.clip(side / 2 - h / 2 + rng.integers(-side // 8, side // 8 + 1), 0, side - h))
                box = np.array([x0 + xs.min(), y0 + ys.min(), x0 + xs.max() + 1, y0 + ys.max() + 1], float)
                img = _composite(backgrounds, layer[..., :3], alpha, x0, y0, look, rng)
                yield img, box, {"kind": c.series, "cutout": c.path.name if c.path else c.meta.get("name")}


def score_sample(detector, img: np.ndarray, box: np.ndarray) -> dict:
    """``height_px`` (the person's box height), ``detected`` (a detection at IoU >= 0.3),
    ``n_keypoints`` (> 0.5 of the matched detection, 0 when missed) and ``iou``."""
    from rangebench.boxes import box_iou

    dets = detector.predict([img], img.shape[0])[0]
    iou = box_iou(box[None], dets.xyxy_px) if len(dets) else np.zeros(0)
    j = int(np.argmax(iou)) if len(iou) else -1
    hit = j >= 0 and iou[j] >= IOU_MATCH
    return {"height_px": round(float(box[3] - box[1]), 2), "detected": bool(hit),
            "n_keypoints": int((dets.kpt_conf[j] > KPT_CONF_VISIBLE).sum()) if hit else 0,
            "iou": round(float(iou[j]), 4) if j >= 0 else 0.0}


def measure_samples(detectors, samples) -> list[list[dict]]:
    """Every detector on every ``(image, box, row)`` sample: per detector its rows
    (``score_sample`` fields + the sample's ``row``), in sample order. The detectors see
    the very same images."""
    dets = list(detectors)
    out: list[list[dict]] = [[] for _ in dets]
    for img, box, row in samples:
        for k, d in enumerate(dets):
            out[k].append({**score_sample(d, img, box), **row})
    return out


def detector_curves(detectors, *, scene: str = "park", n_heights: int = 20, min_px: float = 15.0,
                    max_px: float = 350.0, bodies=DEFAULT_BODIES, intents=DEFAULT_INTENTS,
                    yaws_deg=DEFAULT_YAWS_DEG, seed: int = 0, backgrounds: list[np.ndarray] | None = None,
                    cutouts=(), cutout_repeats: int = 3, show_progress: bool = True) -> list[dict]:
    """Measure and fit the curve of each loaded detector (``detect.load_detector``) on
    the same samples: the avatars, and ``cutouts`` (e.g. the shipped real people) as a
    second kind. Returns one ``detect.curve`` document per detector (not yet written);
    its ``fit`` and band are the avatars', ``kinds`` holds each kind's own curve."""
    from rangebench import progress
    from rangebench.detect.curve import curve_document, kind_curves, model_sha256

    side = detectors[0].cfg.imgsz
    if any(d.cfg.imgsz != side for d in detectors):
        raise ValueError("detectors compared on the same samples need one imgsz")
    rng = np.random.default_rng(seed + 1)
    look = None
    if backgrounds is None:
        backgrounds = scene_ground_crops(scene, side, 8, rng)
        look = _scene_look(scene)
    heights = np.geomspace(min_px, max_px, n_heights)
    n_av = len(bodies) * len(intents) * len(yaws_deg) * len(heights)
    total = n_av + len(cutouts) * len(heights) * cutout_repeats
    with progress.task("detector curve", total, unit="samples", enabled=show_progress) as bar:
        samples = itertools.chain(
            avatar_samples(backgrounds, heights, bodies=bodies, intents=intents, yaws_deg=yaws_deg, seed=seed,
                           look=look, advance=bar.advance),
            cutout_samples(backgrounds, heights, cutouts, repeats=cutout_repeats, seed=seed, look=look,
                           advance=bar.advance))
        rows = measure_samples(detectors, samples)
    names = sorted({c.path.name for c in cutouts if c.path}) if cutouts else []
    how = (f"rangebench detector-curve: {len(bodies)} bodies ({', '.join(bodies)}) x {len(intents)} intents x "
           f"{len(yaws_deg)} yaws x {n_heights} heights {min_px:g}-{max_px:g} px, rendered at 20 deg down onto "
           f"{'the ' + scene + ' ground' if scene else 'given backgrounds'}"
           + (f"; {len(cutouts)} cutouts ({', '.join(names)}) x {cutout_repeats} placements per height" if cutouts
              else "")
           + f"; model at {side} px on a {side} px crop (1x), detected = IoU >= {IOU_MATCH} with the person box, "
             f"seed {seed}")
    edges = np.geomspace(min_px * 0.9, max_px * 1.1, min(n_heights, 16) + 1)
    docs = []
    for det, r in zip(detectors, rows):
        av = [x for x in r if x["kind"] == "avatar"]
        doc = curve_document(av, model=det.weights_path.name, model_sha256=model_sha256(det.weights_path),
                             backend=det.format, imgsz=side, bin_edges_px=edges, how=how)
        doc["conf"] = float(det.cfg.conf)  # the score threshold a detection had to pass
        doc["kinds"] = kind_curves(r, edges)
        doc["samples"] = r
        docs.append(doc)
    return docs


def _scene_look(scene: str):
    try:
        from rangebench.place.blend import FootageLook
        from rangebench.scenes import open_scene

        return FootageLook.from_stats(open_scene(scene, render=False, progress=False).color_stats())
    except Exception:  # noqa: BLE001  (the look is a refinement; defaults when the scene has none)
        return None


def load_cutouts(kind: str = "real") -> list:
    """The shipped cutouts of a kind (``real`` | ``rendered`` | ``any``; ``none``: no cutouts)."""
    from rangebench.bodies.cutout import load_cutout
    from rangebench.errors import field_error
    from rangebench.place.run import available_cutouts

    if kind == "none":
        return []
    if kind not in ("real", "rendered", "any"):
        raise field_error("cutouts", f"expected real, rendered, any or none, got {kind!r}")
    return [load_cutout(c["path"]) for c in available_cutouts(kind=kind)]


def detector_curve(detector, **kw) -> dict:
    """``detector_curves`` of one detector."""
    return detector_curves([detector], **kw)[0]


def curve_figure(doc: dict, path: Path) -> Path:
    """Detection rate and visible keypoints vs person height, with the fit and band."""
    from rangebench.viz.curve_figure import detector_curve_figure

    return detector_curve_figure(doc, path)


def curves_figure(docs: list[dict], path: Path) -> Path:
    """Several models' curves, avatars and cutouts, in one figure."""
    from rangebench.viz.curve_figure import detector_curves_figure

    return detector_curves_figure(docs, path)
