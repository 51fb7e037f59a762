#!/usr/bin/env python
"""Benchmark the tiled pose sweep against SAHI, naive per-tile predict and the bare model.

On the same frames, weights and tile settings (640 px tiles, 128 px overlap, no
full-frame pass so that every method sees exactly the same 32 tiles of a 4K frame):

  (a) ours: ``rangebench.detect.sweep_video`` end to end from an H.264 file (decode,
      tiling, batched model, NMS, shift, merge);
  (b) SAHI ``get_sliced_prediction`` (batch 1 and batch 8) on the decoded frames;
  (c) naive: ultralytics ``YOLO.predict`` on each tile in turn;
  (d) the bare batched model forward on the same prepared tiles at batch 1..32;
  (e) ``--adaptive``: the range-adaptive layouts (``--tiling adaptive``, goals speed and
      range) against the uniform grid, both with the full-frame pass as ``eval`` runs
      them: on the synthetic frames with a stated pose (14 m up, 22 deg down, the park
      camera) and on frames of the rendered park footage with their real poses.

``--int8`` adds the INT8 OpenVINO model (calibrated on the bench's frames) to (a) and
(e), and the adaptive speed goal on the synthetic frames beside SAHI; ``--f32`` runs
OpenVINO at f32, what a CPU without bf16 runs (the INT8 model's other layers too).

Frames: a real person photo (ultralytics' bus.jpg) pasted at several sizes and across
tile borders onto a textured 4K background. SAHI is installed for this script only
(``pip install --target .cache/bench-sahi --no-deps sahi shapely fire termcolor tqdm``; it is
not a project dependency); without it (b) is skipped and said so.

    .venv/bin/python scripts/bench_sweep.py --frames 3 --backends torch,openvino [--json] [--int8] [--f32]
    .venv/bin/python scripts/bench_sweep.py --frames 2 --backends openvino --adaptive-only --park-frames 4 \
        --park-run runs/park_seed0
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import rangebench  # noqa: E402,F401  (offline ultralytics settings)
from rangebench.detect import DetectorConfig, TileConfig, load_detector, sweep_video, tile_grid  # noqa: E402
from rangebench.env import cache_dir  # noqa: E402
from rangebench.types import PoseDetections  # noqa: E402

SAHI_DIR = cache_dir() / "bench-sahi"


def make_frames(n: int, size: tuple[int, int], seed: int = 0) -> list[np.ndarray]:
    """4K frames with 12 people from 80 to 600 px tall, some across tile borders."""
    import cv2

    bus = cv2.imread(str(Path(__import__("ultralytics").__file__).parent / "assets" / "bus.jpg"))[:, :, ::-1]
    people = [bus[395:870, 228:350], bus[390:910, 40:250], bus[380:880, 665:810]]
    rng = np.random.default_rng(seed)
    w, h = size
    base = cv2.resize(rng.integers(60, 200, (h // 16, w // 16, 3)).astype(np.uint8), (w, h),
                      interpolation=cv2.INTER_LINEAR)
    frames = []
    for f in range(n):
        frame = base.copy()
        for k, height in enumerate([80, 100, 120, 140, 160, 200, 240, 300, 380, 450, 520, 600]):
            p = people[k % 3]
            s = height / p.shape[0]
            q = cv2.resize(p, (max(1, round(p.shape[1] * s)), height), interpolation=cv2.INTER_AREA)
            x = int((k * 331 + 40 * f) % (w - q.shape[1] - 1))
            y = int((k * 173 + 15 * f) % (h - height - 1))
            frame[y:y + height, x:x + q.shape[1]] = q
        frames.append(np.ascontiguousarray(frame))
    return frames


def match(a: np.ndarray, b: np.ndarray, thr: float = 0.5, with_b: bool = False):
    """Greedy IoU matching of two box sets; (matched count, IoUs of the matches[, matched
    indices of b])."""
    if len(a) == 0 or len(b) == 0:
        return (0, [], set()) if with_b else (0, [])
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    ar = lambda z: (z[:, 2] - z[:, 0]) * (z[:, 3] - z[:, 1])  # noqa: E731
    iou = inter / (ar(a)[:, None] + ar(b)[None, :] - inter)
    used_a, used_b, ious = set(), set(), []
    for i, j in sorted(np.argwhere(iou >= thr).tolist(), key=lambda ij: -iou[ij[0], ij[1]]):
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            ious.append(float(iou[i, j]))
    return (len(ious), ious, used_b) if with_b else (len(ious), ious)


def _inside(small: np.ndarray, big: np.ndarray, thr: float = 0.7) -> np.ndarray:
    """Which boxes of ``small`` lie mostly (intersection / own area >= thr) inside a box of ``big``."""
    if len(small) == 0 or len(big) == 0:
        return np.zeros(len(small), bool)
    x0 = np.maximum(small[:, None, 0], big[None, :, 0])
    y0 = np.maximum(small[:, None, 1], big[None, :, 1])
    x1 = np.minimum(small[:, None, 2], big[None, :, 2])
    y1 = np.minimum(small[:, None, 3], big[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area = (small[:, 2] - small[:, 0]) * (small[:, 3] - small[:, 1])
    return (inter / np.maximum(area[:, None], 1e-9) >= thr).any(axis=1)


def agreement(ours: list[PoseDetections], theirs: list[np.ndarray], name: str) -> dict:
    """Matched detections (IoU >= 0.5); of the rest, how many of theirs are fragments of
    a person we report whole (a tile-cut piece lying inside one of our boxes)."""
    m = [match(d.xyxy_px, t, with_b=True) for d, t in zip(ours, theirs)]
    n_ours, n_theirs = sum(len(d) for d in ours), sum(len(t) for t in theirs)
    ious = [v for _, vs, _ in m for v in vs]
    n_matched = sum(k for k, _, _ in m)
    inside = 0
    for d, t, (_, _, used) in zip(ours, theirs, m):
        rest = np.array([k for k in range(len(t)) if k not in used], int)
        inside += int(_inside(t[rest].reshape(-1, 4), d.xyxy_px).sum())
    return {"vs": name, "ours": n_ours, "theirs": n_theirs, "matched": n_matched,
            "ours_unmatched": n_ours - n_matched, "theirs_unmatched": n_theirs - n_matched,
            "theirs_inside_ours": inside, "mean_iou": round(float(np.mean(ious)), 4) if ious else None}


def sahi_runner(weights: Path, tile: TileConfig, batch_size: int):
    """A callable running SAHI's sliced prediction on frames -> list of (n, 4) boxes, or
    the reason SAHI is unavailable."""
    if str(SAHI_DIR) not in sys.path and SAHI_DIR.is_dir():
        sys.path.insert(0, str(SAHI_DIR))
    try:
        from sahi import AutoDetectionModel
        from sahi.predict import get_sliced_prediction
    except ImportError as e:
        return f"sahi not importable ({e}); install it with: .venv/bin/python -m pip install --target " \
               f"{SAHI_DIR} --no-deps sahi==0.12.8 shapely fire termcolor tqdm"
    model = AutoDetectionModel.from_pretrained(model_type="ultralytics", model_path=str(weights),
                                               confidence_threshold=0.25, device="cpu", image_size=640)
    ratio = tile.overlap_px / tile.tile_px

    def run(frames):
        out = []
        for f in frames:
            r = get_sliced_prediction(f, model, slice_height=tile.tile_px, slice_width=tile.tile_px,
                                      overlap_height_ratio=ratio, overlap_width_ratio=ratio,
                                      perform_standard_pred=False, postprocess_type="NMS",
                                      postprocess_match_metric="IOU", postprocess_match_threshold=0.5,
                                      verbose=0, batch_size=batch_size)
            out.append(np.array([p.bbox.to_xyxy() for p in r.object_prediction_list], float).reshape(-1, 4))
        return out

    return run


def naive_runner(weights: Path, tile: TileConfig, det):
    """ultralytics ``YOLO.predict`` on each tile in turn (boxes shifted, no merge)."""
    from ultralytics import YOLO

    model = YOLO(str(weights), task="pose")

    def run(frames):
        out = []
        for f in frames:
            h, w = f.shape[:2]
            boxes = []
            for x0, y0, x1, y1 in tile_grid(w, h, tile.tile_px, tile.overlap_px):
                r = model.predict(np.ascontiguousarray(f[y0:y1, x0:x1, ::-1]), imgsz=det.cfg.imgsz, conf=det.cfg.conf,
                                  iou=det.cfg.iou, verbose=False)[0]
                boxes.append(r.boxes.xyxy.numpy() + [x0, y0, x0, y0])
            out.append(np.concatenate(boxes))
        return out

    return run


SYNTH_POSE = {"position_m": [0.0, 0.0, 14.0], "pitch_deg": -22.0, "dfov_deg": 82.0}


def _timed(methods: dict, reps: int, n_frames: dict) -> tuple[dict, dict]:
    """Best-of-``reps`` seconds per frame of each method (rotating the order each round)
    and each method's last output."""
    best = {k: float("inf") for k in methods}
    outputs = {}
    names = list(methods)
    for rep in range(reps):
        for name in names[rep % len(names):] + names[:rep % len(names)]:
            t0 = time.perf_counter()
            outputs[name] = methods[name]()
            best[name] = min(best[name], (time.perf_counter() - t0) / n_frames[name])
            print(f"rep {rep} {name}: {best[name]:.2f} s/frame (best so far)", file=sys.stderr, flush=True)
    return best, outputs


def _park_case(park_run: Path | None, n: int):
    """(name, video, frame indices, camera, poses, about) of ``n`` frames spread over a
    park run folder's composite (read only) or, without one, the most detailed rendered
    park footage, each with its real pose."""
    if park_run is not None:
        from rangebench.runfolder import load_run

        run = load_run(park_run)
        clip = run.clips[0]
        idx = np.linspace(0, clip.n_frames - 1, n).round().astype(int).tolist()
        return ("park", clip.path, idx, run.camera, run.poses[clip.frame_offset:clip.frame_offset + clip.n_frames],
                {"run": str(park_run), "clip": clip.path.name, "frames": idx,
                 "altitude_m": [round(float(run.poses[clip.frame_offset + i].position_m[2]), 2) for i in idx]})
    from rangebench.scenes import load_scene_config
    from rangebench.scenes.catalog import is_rendered
    from rangebench.scenes.footage import ProceduralFootage, footage_root

    cfg = load_scene_config("park")
    done = [ProceduralFootage(cfg, p) for p in sorted((footage_root() / "park").glob("*")) if is_rendered(p)]
    if not done:
        raise RuntimeError("no rendered park footage (rangebench scenes render park) and no --park-run")
    fs = max(done, key=lambda f: f.camera.width_px * f.camera.height_px)
    idx = np.linspace(0, fs.n_frames - 1, n).round().astype(int).tolist()
    return ("park", fs.clip_path, idx, fs.camera, fs.poses,
            {"clip": str(fs.clip_path), "frames": idx,
             "altitude_m": [round(float(fs.poses[i].position_m[2]), 2) for i in idx]})


def adaptive_bench(det, video: Path, n_synth: int, park_frames: int, reps: int, park_run: Path | None = None) -> dict:
    """Uniform grid (+ full-frame pass) vs the adaptive layouts, on the synthetic frames
    with ``SYNTH_POSE`` and on ``park_frames`` frames of the park footage with their
    real poses. Returns s/frame, ratios and tiles per frame."""
    from rangebench import camera as geo
    from rangebench.detect.adaptive import AdaptiveConfig, tiler_for, uniform_layout

    tile = TileConfig()  # eval's default: 640/128 with the full-frame pass
    out: dict = {"tile": {"tile_px": tile.tile_px, "overlap_px": tile.overlap_px, "full_frame": True}}
    cases = []
    cam = geo.intrinsics(*_video_size(video), dfov_deg=SYNTH_POSE["dfov_deg"])
    pose = geo.camera_pose(SYNTH_POSE["position_m"], pitch_rad=np.radians(SYNTH_POSE["pitch_deg"]))
    cases.append(("synthetic", video, list(range(n_synth)), cam, [pose] * n_synth, dict(SYNTH_POSE)))
    if park_frames:
        try:
            cases.append(_park_case(park_run, park_frames))
        except Exception as e:  # noqa: BLE001  (a bench: say why the park rows are missing)
            out["park_skipped"] = f"{type(e).__name__}: {e}"
    for name, path, idx, cam, poses, about in cases:
        methods, n_of, tilers = {}, {}, {}
        methods["uniform"] = lambda p=path, i=idx: [x for _, x in sweep_video(det, p, tile, frames=i, progress=False)]
        for goal in ("speed", "range"):
            tilers[goal] = tiler_for(det.weights_path, det.cfg.imgsz, cam, poses, AdaptiveConfig(goal=goal), tile)
            methods[f"adaptive-{goal}"] = (lambda p=path, i=idx, t=tilers[goal]: [
                x for _, x in sweep_video(det, p, tile, frames=i, progress=False, layouts=t.layout)])
        for k in methods:
            n_of[k] = len(idx)
        list(sweep_video(det, path, tile, frames=idx[:1], progress=False))  # warm-up
        best, outs = _timed(methods, reps, n_of)
        lay = {g: tilers[g].layout(idx[0]) for g in tilers}
        uni = uniform_layout(cam.width_px, cam.height_px, tile, det.cfg.imgsz)
        size = (cam.width_px, cam.height_px)
        out[name] = {
            "about": about, "n_frames": len(idx), "s_per_frame": {k: round(v, 4) for k, v in best.items()},
            "speed_up_vs_uniform": {k: round(best["uniform"] / v, 3) for k, v in best.items() if k != "uniform"},
            "model_inputs_per_frame_first": {"uniform": round(uni.cost(det.cfg.imgsz, size, tile.full_frame_imgsz), 2),
                                             **{f"adaptive-{g}": round(lay[g].cost(det.cfg.imgsz, size,
                                                                                   tile.full_frame_imgsz), 2)
                                                for g in lay}},
            "n_detections": {k: int(sum(len(d) for d in v)) for k, v in outs.items()},
            "layout_first_frame": {g: lay[g].summary() for g in lay},
        }
    return out


def _int8_detector(a, video: Path, prec: str):
    """The INT8 OpenVINO detector, calibrated on the bench video's own frames (``detect.int8``)."""
    from rangebench.detect.int8 import load_int8_detector

    return load_int8_detector(DetectorConfig(backend="openvino", batch=a.batch, precision="int8"), [video],
                              TileConfig(tile_px=640, overlap_px=128, full_frame=False))


def _add_int8_methods(a, methods: dict, dets: dict, video: Path, tile, n: int, prec: str) -> None:
    """(a) with INT8: the uniform sweep on the INT8 model, and the adaptive speed goal (the
    synthetic frames' stated pose, eval's full-frame rule) on the f32/bf16 and INT8 models."""
    from rangebench import camera as geo
    from rangebench.detect.adaptive import AdaptiveConfig, tiler_for

    dets["openvino-int8"] = _int8_detector(a, video, prec)
    methods["ours:openvino-int8"] = lambda: [x for _, x in sweep_video(dets["openvino-int8"], video, tile,
                                                                       progress=False)]
    cam = geo.intrinsics(*_video_size(video), dfov_deg=SYNTH_POSE["dfov_deg"])
    pose = geo.camera_pose(SYNTH_POSE["position_m"], pitch_rad=np.radians(SYNTH_POSE["pitch_deg"]))
    full = TileConfig()  # eval's tiles: the full-frame pass where the layout needs it
    for name in ("openvino", "openvino-int8"):
        d = dets[name]
        t = tiler_for(d.weights_path, d.cfg.imgsz, cam, [pose] * n, AdaptiveConfig(goal="speed"), full)
        methods[f"adaptive-speed:{name}"] = (lambda d, t: lambda: [
            x for _, x in sweep_video(d, video, full, progress=False, layouts=t.layout)])(d, t)


def _video_size(path: Path) -> tuple[int, int]:
    from rangebench.video import probe

    info = probe(path)
    return info["width_px"], info["height_px"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--size", default="3840x2160")
    ap.add_argument("--backends", default="torch,openvino")
    ap.add_argument("--batch", type=int, default=8, help="our sweep's tiles per forward")
    ap.add_argument("--bare-batches", default="1,8,16")
    ap.add_argument("--reps", type=int, default=3, help="rounds; every method runs once per round, best kept")
    ap.add_argument("--no-sahi", action="store_true")
    ap.add_argument("--no-naive", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--out", type=Path, help="also write the results JSON here")
    ap.add_argument("--adaptive", action=argparse.BooleanOptionalAction, default=True,
                    help="also time the adaptive layouts (uniform + full-frame pass as the baseline)")
    ap.add_argument("--adaptive-only", action="store_true", help="only the adaptive comparison (e)")
    ap.add_argument("--park-frames", type=int, default=2, help="park frames for (e); 0: none")
    ap.add_argument("--park-run", type=Path, help="park run folder for (e) (read only; default: the rendered "
                                                   "park footage)")
    ap.add_argument("--int8", action="store_true",
                    help="also the INT8 OpenVINO model (calibrated on the bench's own frames): uniform sweep and "
                         "adaptive speed goal beside SAHI in (a)-(d), and every layout of (e)")
    ap.add_argument("--f32", action="store_true",
                    help="OpenVINO at f32 (INFERENCE_PRECISION_HINT): what a CPU without bf16 runs; the INT8 "
                         "model's non-quantised layers too")
    a = ap.parse_args(argv)
    import os

    w, h = (int(v) for v in a.size.lower().split("x"))
    tile = TileConfig(tile_px=640, overlap_px=128, full_frame=False)
    frames = make_frames(a.frames, (w, h))
    n = len(frames)
    grid = tile_grid(w, h, tile.tile_px, tile.overlap_px)
    res: dict = {"size": [w, h], "frames": n, "reps": a.reps, "n_tiles_per_frame": len(grid),
                 "tile": {"tile_px": 640, "overlap_px": 128, "full_frame": False}, "sweep_batch": a.batch,
                 "cpu_count": os.cpu_count(), "load_avg_start": os.getloadavg()}
    from rangebench.video import VideoWriter

    td = tempfile.TemporaryDirectory()
    video = Path(td.name) / "bench.mp4"
    with VideoWriter(video, 30, w, h, crf=18) as vw:
        for f in frames:
            vw.write(f)
    prec = "f32" if a.f32 else "auto"
    res["openvino_precision"] = prec
    if a.adaptive_only:
        be = a.backends.split(",")[-1]
        cfg = DetectorConfig(backend=be, batch=a.batch, precision=prec if be == "openvino" else "auto")
        res["adaptive"] = {be: adaptive_bench(load_detector(cfg), video, n, a.park_frames, a.reps, a.park_run)}
        if a.int8 and be == "openvino":
            res["adaptive"]["openvino-int8"] = adaptive_bench(_int8_detector(a, video, prec), video, n,
                                                              a.park_frames, a.reps, a.park_run)
        res["load_avg_end"] = os.getloadavg()
        td.cleanup()
        text = json.dumps(res, indent=None if a.json else 2, default=float)
        if a.out:
            a.out.write_text(json.dumps(res, indent=2, default=float) + "\n")
        print(text)
        return 0
    tiles = [f[y0:y1, x0:x1] for f in frames for (x0, y0, x1, y1) in grid]
    methods: dict = {}   # name -> callable returning per-frame boxes or detections
    dets: dict = {}
    backends = a.backends.split(",")
    for be in backends:
        det = load_detector(DetectorConfig(backend=be, batch=a.batch, precision=prec if be == "openvino" else "auto"))
        dets[be] = det
        methods[f"ours:{be}"] = (lambda d: lambda: [x for _, x in sweep_video(d, video, tile, progress=False)])(det)
        pix = det.to_float(det.prepare(tiles).pixels)  # ultralytics' input, converted beforehand (not timed)
        for b in (int(v) for v in a.bare_batches.split(",")):
            methods[f"bare:{be}:b{b}"] = (lambda d, b: lambda: [d.forward_float(pix_[i:i + b])
                                                                for pix_ in (pix,)
                                                                for i in range(0, len(pix_), b)])(det, b)
    if a.int8 and "openvino" in dets:
        _add_int8_methods(a, methods, dets, video, tile, n, prec)
    weights = next(iter(dets.values())).weights_path
    ref_det = dets.get("torch", next(iter(dets.values())))
    if not a.no_naive:
        run = naive_runner(weights, tile, ref_det)
        methods["naive:torch"] = lambda: run(frames)
    if not a.no_sahi:
        for bs in (1, 8):
            run_s = sahi_runner(weights, tile, bs)
            if isinstance(run_s, str):
                res["sahi_skipped"] = run_s
                break
            methods[f"sahi:torch:b{bs}"] = (lambda r: lambda: r(frames))(run_s)
    for name, fn in methods.items():  # warm-up: first calls allocate and compile
        print(f"warm-up {name}", file=sys.stderr, flush=True)
        if name.startswith("ours:"):
            list(sweep_video(dets[name.split(":")[1]], video, tile, frames=[0], progress=False))
        else:
            fn()
    best = {k: float("inf") for k in methods}
    outputs = {}
    names = list(methods)
    for rep in range(a.reps):
        order = names[rep % len(names):] + names[:rep % len(names)]  # rotate: no method always runs first
        for name in order:
            t0 = time.perf_counter()
            outputs[name] = methods[name]()
            best[name] = min(best[name], (time.perf_counter() - t0) / n)
            print(f"rep {rep} {name}: {best[name]:.2f} s/frame (best so far)", file=sys.stderr, flush=True)
    if a.adaptive:
        res["adaptive"] = {be: adaptive_bench(dets[be], video, n, a.park_frames, a.reps, a.park_run) for be in backends}
    td.cleanup()
    res["s_per_frame"] = {k: round(v, 4) for k, v in best.items()}
    res["load_avg_end"] = os.getloadavg()
    ratios = {}
    for be in backends:
        bare = {k: v for k, v in best.items() if k.startswith(f"bare:{be}:")}
        kb = min(bare, key=bare.get)
        ratios[f"ours:{be} / best bare:{be} ({kb.split(':')[-1]})"] = round(best[f"ours:{be}"] / bare[kb], 3)
        for k in best:
            if k.startswith(("sahi:", "naive:")):
                ratios[f"ours:{be} speed-up vs {k}"] = round(best[k] / best[f"ours:{be}"], 2)
    for mine in (k for k in best if k.startswith(("ours:openvino-int8", "adaptive-"))):
        for k in best:
            if k.startswith("sahi:"):
                ratios[f"{mine} speed-up vs {k}"] = round(best[k] / best[mine], 2)
    res["ratios"] = ratios
    agree = {}
    ref_name = "ours:torch" if "ours:torch" in outputs else f"ours:{backends[0]}"
    ref = outputs[ref_name]
    for k, out in outputs.items():
        if k.startswith("sahi:") or (k.startswith("ours:") and k != ref_name):
            boxes = [o.xyxy_px if isinstance(o, PoseDetections) else o for o in out]
            agree[f"{ref_name} vs {k}"] = agreement(ref, boxes, k)
    res["agreement"] = agree
    text = json.dumps(res, indent=None if a.json else 2, default=float)
    if a.out:
        a.out.write_text(json.dumps(res, indent=2, default=float) + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    from rangebench.env import configure

    configure()  # offline / headless settings (import rangebench sets none)
    raise SystemExit(main())
