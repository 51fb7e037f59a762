"""The tiled sweep: tiles (+ an optional reduced full-frame pass) -> batched model ->
detections shifted back to frame coordinates -> duplicates merged.

``sweep_video`` decodes and prepares the next frame's batches in a worker thread while
the model runs on the current one (video decoding, resizing and the model's native code
all release the GIL).
"""

from __future__ import annotations

import logging
import queue
import threading
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from rangebench import progress as reporting
from rangebench.detect.adaptive import TileLayout
from rangebench.detect.backend import PoseDetector, PreparedBatch
from rangebench.detect.tiling import TileConfig, merge_detections, tile_grid
from rangebench.errors import field_error, file_error
from rangebench.types import PoseDetections

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PreparedFrame:
    """One frame cut and prepared for the model: batches plus, per batch, each image's
    source label, offset in the frame (x0, y0) and region (x0, y0, x1, y1)."""

    size: tuple[int, int]
    batches: list[PreparedBatch]
    sources: list[list[str]]
    regions: list[np.ndarray]


def sweep_plan(width_px: int, height_px: int, tile_cfg: TileConfig) -> tuple[list[tuple[int, int, int, int]], bool]:
    """The tiles of a frame and whether the full-frame pass runs (not when one tile
    already is the whole frame)."""
    grid = tile_grid(width_px, height_px, tile_cfg.tile_px, tile_cfg.overlap_px)
    single = len(grid) == 1 and grid[0] == (0, 0, width_px, height_px)
    return grid, bool(tile_cfg.full_frame and not single)


def prepare_frame(detector: PoseDetector, frame_rgb: np.ndarray, tile_cfg: TileConfig) -> PreparedFrame:
    """Cut a frame (H, W, 3) RGB uint8 into tiles and prepare the model batches."""
    if frame_rgb.ndim != 3 or frame_rgb.shape[2] != 3:
        raise ValueError(f"frame must be (H, W, 3) RGB, got {frame_rgb.shape}")
    h, w = frame_rgb.shape[:2]
    grid, full = sweep_plan(w, h, tile_cfg)
    batches, sources, regions = [], [], []
    # Tiles at the right/bottom edge may be narrower when the image is smaller than a
    # tile; group tiles by size so that each batch has one input shape.
    by_size: dict[tuple[int, int], list[int]] = {}
    for i, (x0, y0, x1, y1) in enumerate(grid):
        by_size.setdefault((x1 - x0, y1 - y0), []).append(i)
    bs = detector.cfg.batch
    for idx in by_size.values():
        for k in range(0, len(idx), bs):
            chunk = idx[k:k + bs]
            crops = [frame_rgb[grid[i][1]:grid[i][3], grid[i][0]:grid[i][2]] for i in chunk]
            # imgsz is the model side for a full tile; a tile smaller than tile_px (image
            # smaller than a tile) keeps the same magnification.
            tw, th = crops[0].shape[1], crops[0].shape[0]
            imgsz = max(32, round(detector.cfg.imgsz * max(tw, th) / tile_cfg.tile_px))
            batches.append(detector.prepare(crops, imgsz))
            sources.append([f"tile:{i}" for i in chunk])
            regions.append(np.array([grid[i] for i in chunk], float))
    if full:
        # never above the frame's own resolution: the pass is for people too big for a tile
        side = min(tile_cfg.full_frame_imgsz, -(-max(w, h) // detector.stride) * detector.stride)
        batches.append(detector.prepare([frame_rgb], side))
        sources.append(["full"])
        regions.append(np.array([[0, 0, w, h]], float))
    return PreparedFrame((w, h), batches, sources, regions)


def prepare_layout(detector: PoseDetector, frame_rgb: np.ndarray, layout: TileLayout,
                   tile_cfg: TileConfig) -> PreparedFrame:
    """Cut a frame along a ``TileLayout`` (uniform: exactly ``prepare_frame``).

    Each adaptive tile is resized by its own scale into its model input
    (``TileLayout.input_hw``: ``imgsz`` wide, as tall as its band's tile row needs, a
    multiple of 128 px up to 1024; padded bottom/right), and tiles are batched by input
    shape, so tiles of every scale share the few shapes (one dynamic export); source
    labels carry tile, band and scale
    (``tile:i:b1:s2``)."""
    if layout.mode == "uniform":
        return prepare_frame(detector, frame_rgb, tile_cfg)
    import cv2

    h, w = frame_rgb.shape[:2]
    side = detector.cfg.imgsz
    batches, sources, regions = [], [], []
    bs = detector.cfg.batch
    by_shape: dict[tuple[int, int], list[int]] = {}
    for i in range(len(layout.tiles)):
        by_shape.setdefault(layout.input_hw(i, side), []).append(i)
    for (ih, iw), members in by_shape.items():
        for k in range(0, len(members), bs):
            idx = members[k:k + bs]
            out = np.full((len(idx), ih, iw, 3), 114, np.uint8)
            scales, sizes = np.zeros((len(idx), 2)), np.zeros((len(idx), 2), int)
            for j, i in enumerate(idx):
                x0, y0, x1, y1 = (int(v) for v in layout.tiles[i])
                crop = frame_rgb[y0:y1, x0:x1]
                s = float(layout.tile_scale[i])
                rw, rh = min(iw, max(1, round((x1 - x0) * s))), min(ih, max(1, round((y1 - y0) * s)))
                interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
                out[j, :rh, :rw] = crop if (rw, rh) == (x1 - x0, y1 - y0) else cv2.resize(crop, (rw, rh),
                                                                                           interpolation=interp)
                scales[j], sizes[j] = (rw / (x1 - x0), rh / (y1 - y0)), (x1 - x0, y1 - y0)
            batches.append(PreparedBatch(out, scales, sizes))
            sources.append([layout.source(i) for i in idx])
            regions.append(layout.tiles[idx].astype(float))
    if layout.full_frame:
        pix = min(tile_cfg.full_frame_imgsz, -(-max(w, h) // detector.stride) * detector.stride)
        batches.append(detector.prepare([frame_rgb], pix))
        sources.append(["full"])
        regions.append(np.array([[0, 0, w, h]], float))
    return PreparedFrame((w, h), batches, sources, regions)


def run_prepared(detector: PoseDetector, prep: PreparedFrame, tile_cfg: TileConfig) -> PoseDetections:
    """Model + NMS on every batch of a prepared frame, shift to frame coordinates, merge."""
    parts, regs, scales = [], [], []
    raws = detector.forward_many([b.pixels for b in prep.batches])
    for batch, raw, srcs, region in zip(prep.batches, raws, prep.sources, prep.regions):
        for dets, src, reg, sc in zip(detector.postprocess(raw, batch, clip_keypoints=False), srcs, region,
                                      batch.scales):
            if not len(dets):
                continue
            d = dets.shifted(reg[0], reg[1])
            parts.append(PoseDetections(d.xyxy_px, d.score, d.kpt_xy_px, d.kpt_conf, source=(src,) * len(d)))
            regs.append(np.tile(reg, (len(d), 1)))
            scales.append(np.full(len(d), float(np.mean(sc))))
    if not parts:
        return PoseDetections.empty()
    merged = merge_detections(PoseDetections.concat(parts), np.concatenate(regs), np.concatenate(scales),
                              prep.size, tile_cfg)
    return replace(merged, kpt_xy_px=np.clip(merged.kpt_xy_px, 0, prep.size))


def sweep_frame(detector: PoseDetector, frame_rgb: np.ndarray, tile_cfg: TileConfig | None = None,
                layout: TileLayout | None = None) -> PoseDetections:
    """Pose detections of one frame (H, W, 3) RGB uint8 in frame pixels.

    Every tile of ``tile_grid`` runs through the model in batches of
    ``detector.cfg.batch``, plus the full-frame pass when enabled; boxes and keypoints
    are shifted back to the frame and duplicates merged (``merge_detections``).
    ``.source`` of each detection says which tile(s)/pass saw it: ``"tile:3"``,
    ``"tile:3+tile:4"``, ``"tile:7+full"``, ``"full"``. ``layout``: sweep these tiles
    instead (``detect.adaptive``; labels ``"tile:3:b1:s2"``).
    """
    tile_cfg = tile_cfg or TileConfig()
    prep = prepare_frame(detector, frame_rgb, tile_cfg) if layout is None else \
        prepare_layout(detector, frame_rgb, layout, tile_cfg)
    return run_prepared(detector, prep, tile_cfg)


_DONE = object()


def sweep_video(detector: PoseDetector, video_path: str | Path, tile_cfg: TileConfig | None = None, *,
                frames: Iterable[int] | None = None, stride: int = 1,
                progress: bool = True,
                layouts: Callable[[int], TileLayout] | None = None) -> Iterator[tuple[int, PoseDetections]]:
    """Sweep the frames of a video, yielding ``(frame_index, PoseDetections)`` in order.

    ``frames``: which frame indices (default all); ``stride``: keep every ``stride``-th of
    them. ``layouts(frame_index)``: each frame's tiles (``detect.adaptive``; default the
    uniform grid of ``tile_cfg``). Decoding and tiling of the next frame run in a worker thread while the model
    runs on the current one. A missing or unreadable video, or a requested frame beyond
    its end, is one ``RangebenchError``.
    """
    from rangebench import video

    tile_cfg = tile_cfg or TileConfig()
    if stride < 1:
        raise field_error("stride", f"expected >= 1, got {stride}")
    info = video.probe(video_path)
    n = info["n_frames"]
    if frames is None:
        wanted = list(range(0, n, stride))
    else:
        wanted = sorted({int(f) for f in frames})[::stride]
        if wanted and (wanted[0] < 0 or wanted[-1] >= n):
            bad = wanted[0] if wanted[0] < 0 else wanted[-1]
            raise file_error(video_path, f"has {n} frames, frame {bad} requested")
    if not wanted:
        return
    wanted_set = set(wanted)

    q: queue.Queue = queue.Queue(maxsize=2)
    stop = threading.Event()

    def produce():
        try:
            for i, frame in video.iter_frames(video_path, wanted[0], wanted[-1] + 1):
                if stop.is_set():
                    return
                if i in wanted_set:
                    prep = prepare_frame(detector, frame, tile_cfg) if layouts is None else \
                        prepare_layout(detector, frame, layouts(i), tile_cfg)
                    q.put((i, prep))
            q.put(_DONE)
        except BaseException as e:  # handed to the consumer, raised there
            q.put(e)

    worker = threading.Thread(target=produce, name="sweep-decode", daemon=True)
    worker.start()
    bar = reporting.start(f"sweep {Path(video_path).name}", len(wanted), enabled=progress)
    seen = 0
    try:
        while True:
            item = q.get()
            if item is _DONE:
                break
            if isinstance(item, BaseException):
                raise item
            i, prep = item
            dets = run_prepared(detector, prep, tile_cfg)
            seen += 1
            bar.advance()
            yield i, dets
    finally:
        stop.set()
        while worker.is_alive():  # unblock a producer waiting on a full queue
            try:
                q.get_nowait()
            except queue.Empty:
                worker.join(timeout=0.05)
        bar.close()
    if seen < len(wanted):
        raise file_error(video_path, f"ended after {seen} of {len(wanted)} requested frames (truncated video?)")


class LiveSweeper:
    """Sweeps the frames of a run's clips one at a time, in increasing order, each with
    the adaptive layout of a pose given at that moment (replay: the live telemetry's).

    ``clips``: ``(path, frame_offset, n_frames)`` per video; ``tiler``: an
    ``adaptive.AdaptiveTiler`` whose ``pose_of`` is ignored here (the pose comes with
    each call). ``detect(frame_index, pose) -> (PoseDetections, TileLayout)``."""

    def __init__(self, detector: PoseDetector, clips, tiler, tile_cfg: TileConfig):
        self.detector, self.clips, self.tiler, self.tile_cfg = detector, list(clips), tiler, tile_cfg
        self._it, self._clip = None, None

    def _frame(self, f: int) -> np.ndarray:
        from rangebench import video

        k = next((k for k, (_, off, n) in enumerate(self.clips) if off <= f < off + n), None)
        if k is None:
            from rangebench.errors import RangebenchError

            raise RangebenchError(f"frame {f} is in no clip of the run")
        path, off, n = self.clips[k]
        if self._clip != k or self._it is None or self._next > f - off:
            self._it, self._clip, self._next = video.iter_frames(path, f - off, n), k, f - off
        for i, frame in self._it:
            self._next = i + 1
            if i == f - off:
                return frame
        raise file_error(path, f"ended before frame {f - off}")

    def detect(self, frame_index: int, pose) -> tuple[PoseDetections, TileLayout]:
        from rangebench.detect.adaptive import adaptive_layout, uniform_layout

        t = self.tiler
        frame = self._frame(int(frame_index))
        if pose is None:
            lay = uniform_layout(frame.shape[1], frame.shape[0], self.tile_cfg, self.detector.cfg.imgsz)
        else:
            lay = adaptive_layout(t.camera, pose, t.band, t.cfg, self.tile_cfg, self.detector.cfg.imgsz)
        return sweep_frame(self.detector, frame, self.tile_cfg, layout=lay), lay
