"""INT8 OpenVINO pose models: post-training quantisation (NNCF) calibrated on the run's
own footage, cached by weights hash + calibration-set hash.

The only module that imports nncf. Calibration samples are the sweep's own model inputs
(tiles and the reduced full-frame pass, cut by ``prepare_frame``) from frames spread
over the videos that will be swept, so the quantisation ranges fit what the model sees;
no dataset is downloaded.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import logging
import os
import shutil
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from rangebench.detect.backend import (
    DetectorConfig,
    PoseDetector,
    exported_model,
    load_detector,
    model_format,
    read_openvino_model,
    resolve_model,
    save_openvino_model,
)
from rangebench.detect.tiling import TileConfig
from rangebench.env import cache_dir
from rangebench.errors import RangebenchError, field_error, file_error
from rangebench.runio import file_sha256, publish

log = logging.getLogger(__name__)

CALIB_FRAMES = 8  # frames spread over the videos
CALIB_SAMPLES = 96  # model inputs (tiles + full-frame passes) used by NNCF
INT8_FORMAT = "nncf-ptq-mixed-v1"  # bumps the cache when the recipe below changes


@dataclass(frozen=True)
class CalibrationSet:
    """Model inputs for calibration: ``pixels`` uint8 (1, H, W, 3) each, letterboxed as
    the sweep feeds them; ``key`` names the set (videos' hashes, frames, tiling)."""

    pixels: tuple[np.ndarray, ...]
    key: str


def calibration_key(video_paths: Sequence[str | Path], frames: Sequence[tuple[int, int]], tile_cfg: TileConfig,
                    imgsz: int, n_samples: int) -> str:
    """sha256 (hex) of what the calibration set is made of: the videos' content hashes,
    the (video, frame) picks, the tiling and model input size, the sample count."""
    h = hashlib.sha256(INT8_FORMAT.encode())
    for p in video_paths:
        h.update(file_sha256(p).encode())
    h.update(repr((list(frames), tile_cfg.tile_px, tile_cfg.overlap_px, tile_cfg.full_frame,
                   tile_cfg.full_frame_imgsz, imgsz, n_samples)).encode())
    return h.hexdigest()


def calibration_frames(n_frames_per_video: Sequence[int], n_frames: int = CALIB_FRAMES) -> list[tuple[int, int]]:
    """``n_frames`` (video index, frame index) picks spread evenly over all videos' frames."""
    total = int(sum(n_frames_per_video))
    if total < 1:
        raise RangebenchError("INT8 calibration: the videos hold no frames")
    picks = sorted({int(g) for g in np.linspace(0, total - 1, min(n_frames, total)).round()})
    out, offset = [], 0
    for v, n in enumerate(n_frames_per_video):
        out += [(v, g - offset) for g in picks if offset <= g < offset + n]
        offset += n
    return out


def calibration_set(detector: PoseDetector, video_paths: Sequence[str | Path], tile_cfg: TileConfig,
                    n_frames: int = CALIB_FRAMES, n_samples: int = CALIB_SAMPLES, seed: int = 0) -> CalibrationSet:
    """Calibration inputs from frames spread over ``video_paths``: every frame's full-frame
    pass plus tiles drawn (seeded) from all tiles, ``n_samples`` in all."""
    from rangebench import video
    from rangebench.detect.sweep import prepare_frame

    counts = [video.probe(p)["n_frames"] for p in video_paths]
    picks = calibration_frames(counts, n_frames)
    full, tiles = [], []
    for v, p in enumerate(video_paths):
        wanted = sorted(f for vv, f in picks if vv == v)
        if not wanted:
            continue
        for i, frame in video.iter_frames(p, wanted[0], wanted[-1] + 1):
            if i not in wanted:
                continue
            prep = prepare_frame(detector, frame, tile_cfg)
            for b, srcs in zip(prep.batches, prep.sources):
                for k, s in enumerate(srcs):
                    (full if s == "full" else tiles).append(b.pixels[k:k + 1].copy())
    rng = np.random.default_rng(seed)
    n_tiles = max(0, min(len(tiles), n_samples - len(full)))
    chosen = sorted(rng.choice(len(tiles), n_tiles, replace=False)) if n_tiles else []
    pixels = tuple(full + [tiles[i] for i in chosen])
    if not pixels:
        raise RangebenchError("INT8 calibration: no frames could be read from " + ", ".join(map(str, video_paths)))
    return CalibrationSet(pixels, calibration_key(video_paths, picks, tile_cfg, detector.cfg.imgsz, n_samples))


def quantize_openvino(src_model: Path, calib: CalibrationSet, out_dir: Path) -> Path:
    """INT8 copy of the f32 OpenVINO model folder ``src_model`` in ``out_dir`` (written to a
    temporary folder and renamed). NNCF's MIXED preset (symmetric weights, asymmetric
    activations) with the pose head's box/keypoint decoding kept in float, as
    ultralytics' own INT8 export does (quantising it shifts keypoints by pixels)."""
    try:
        import nncf
    except ImportError:
        raise field_error("precision", "int8 needs nncf (pip install nncf==3.4.0)") from None
    if out_dir.exists():
        return out_dir
    model = read_openvino_model(src_model)
    head = _head_prefix(model)
    ignored = nncf.IgnoredScope(patterns=[f".*{head}/.*/Add", f".*{head}/.*/Sub.*", f".*{head}/.*/Mul.*",
                                          f".*{head}/.*/Div.*", f".*{head}\\.dfl.*"],
                                types=["Sigmoid"], validate=False) if head else None
    data = nncf.Dataset(list(calib.pixels), _to_nchw_float)
    tmp = out_dir.parent / f".{out_dir.name}.{os.getpid()}.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        nncf.set_log_level(logging.ERROR)
        # NNCF draws rich progress bars on stdout; the library prints nothing
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            q = nncf.quantize(model, data, preset=nncf.QuantizationPreset.MIXED, subset_size=len(calib.pixels),
                              ignored_scope=ignored)
        src_dir = src_model if src_model.is_dir() else src_model.parent
        stem = src_model.stem if src_model.is_file() else src_model.name.removesuffix("_openvino_model")
        save_openvino_model(q, tmp / f"{stem}.xml")
        for meta in src_dir.glob("*.yaml"):  # ultralytics' metadata (stride, names, kpt_shape)
            shutil.copyfile(meta, tmp / meta.name)
        publish(tmp, out_dir)  # another process may have won the race: use its model
    except RangebenchError:
        raise
    except Exception as e:
        raise RangebenchError(f"{src_model}: INT8 quantisation failed ({type(e).__name__}: {e})") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out_dir


def _head_prefix(model) -> str | None:
    """``__module.model.23`` for ultralytics' last (Pose) module, from the op names."""
    import re

    idx = [int(m.group(1)) for op in model.get_ops()
           if (m := re.match(r"__module\.model\.(\d+)[./]", op.get_friendly_name()))]
    return f"__module.model.{max(idx)}" if idx else None


def _to_nchw_float(pixels: np.ndarray) -> np.ndarray:
    """uint8 (1, H, W, 3) -> the f32 graph's input (1, 3, H, W) in [0, 1]."""
    return np.ascontiguousarray(pixels.transpose(0, 3, 1, 2), dtype=np.float32) / np.float32(255.0)


def int8_model_dir(f32_model: Path, calib_key: str, root: Path | None = None) -> Path:
    """Cache folder of the INT8 model:
    ``<root>/int8-<sha256(f32 weights .bin)[:16]>-<calibration key[:16]>/<f32 folder name>``
    (``root`` defaults to ``cache_dir()/models``)."""
    root = root or cache_dir() / "models"
    weights = next(f32_model.glob("*.bin"), None) if f32_model.is_dir() else f32_model.with_suffix(".bin")
    if weights is None or not weights.exists():
        raise RangebenchError(f"{f32_model}: OpenVINO model without its .bin weights")
    name = f32_model.name if f32_model.is_dir() else f32_model.stem + "_openvino_model"
    return root / f"int8-{file_sha256(weights)[:16]}-{calib_key[:16]}" / name


def int8_model(cfg: DetectorConfig, video_paths: Sequence[str | Path], tile_cfg: TileConfig | None = None,
               *, n_frames: int = CALIB_FRAMES, n_samples: int = CALIB_SAMPLES,
               root: Path | None = None) -> tuple[Path, str]:
    """(INT8 OpenVINO model folder, calibration key) of ``cfg``'s weights, calibrated on
    frames of ``video_paths`` swept with ``tile_cfg``; quantised here the first time."""
    if cfg.backend != "openvino":
        raise field_error("precision", f"int8 needs the openvino backend, got {cfg.backend!r}")
    tile_cfg = tile_cfg or TileConfig()
    from rangebench import video

    weights = resolve_model(cfg.model)
    fmt = model_format(weights)
    if fmt not in ("torch", "openvino"):
        raise file_error(weights, f"precision int8 needs an OpenVINO model or .pt weights, got {fmt}")
    f32_path = exported_model(weights, "openvino", cfg.imgsz, cfg.trust_model_code) if fmt == "torch" else weights
    counts = [video.probe(p)["n_frames"] for p in video_paths]
    key = calibration_key(video_paths, calibration_frames(counts, n_frames), tile_cfg, cfg.imgsz, n_samples)
    out = int8_model_dir(f32_path, key, root)
    if not out.exists():
        from rangebench import progress

        progress.message(f"quantising {weights.name} to INT8 once, on {n_samples} inputs from {n_frames} frames of "
                         f"{', '.join(Path(p).name for p in video_paths)} (about a minute; cached in {out.parent})")
        f32 = load_detector(replace(cfg, precision="f32"))  # cuts the calibration inputs as the sweep does
        calib = calibration_set(f32, video_paths, tile_cfg, n_frames, n_samples)
        out.parent.mkdir(parents=True, exist_ok=True)
        quantize_openvino(f32_path, calib, out)
    return out, key


def load_int8_detector(cfg: DetectorConfig, video_paths: Sequence[str | Path], tile_cfg: TileConfig | None = None,
                       *, n_frames: int = CALIB_FRAMES, n_samples: int = CALIB_SAMPLES,
                       root: Path | None = None) -> PoseDetector:
    """The INT8 OpenVINO detector of ``cfg`` (``precision="int8"``): ``int8_model`` loaded."""
    path, key = int8_model(cfg, video_paths, tile_cfg, n_frames=n_frames, n_samples=n_samples, root=root)
    det = load_detector(cfg, exported=path)
    det.calibration_key = key
    return det
