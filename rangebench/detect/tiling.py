"""Tile grids and the merge of detections that several tiles (or the full-frame pass) saw.

Pure numpy; no model here. Coordinates are frame pixels, boxes ``(x0, y0, x1, y1)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rangebench.boxes import box_iou
from rangebench.types import PoseDetections


@dataclass(frozen=True)
class TileConfig:
    """How a frame is cut into tiles and how the per-tile detections are merged.

    ``tile_px`` is the tile side in frame pixels; the model input size is separate
    (``DetectorConfig.imgsz``), so ``tile_px=320`` at ``imgsz=640`` upsamples 2x.
    ``full_frame`` adds one pass over the whole frame with its long side resized to
    ``full_frame_imgsz`` for near people that do not fit in a tile. Two detections from
    different tiles/passes are one person when their IoU >= ``merge_iou``, or, when one
    of them is cut by an inner edge of its tile (within ``edge_margin_px``), when their
    boxes clipped to the area both tiles see have IoU >= ``merge_iou`` (a cut view and a
    whole one, or two cut views of a person larger than the overlap, agree there).
    """

    tile_px: int = 640
    overlap_px: int = 128
    full_frame: bool = True
    full_frame_imgsz: int = 1280
    merge_iou: float = 0.5
    edge_margin_px: float = 4.0

    def __post_init__(self):
        if int(self.tile_px) < 32:
            raise ValueError(f"tile_px must be >= 32, got {self.tile_px}")
        if not 0 <= int(self.overlap_px) < int(self.tile_px):
            raise ValueError(f"overlap_px must be in [0, tile_px), got {self.overlap_px} for tile_px {self.tile_px}")
        if int(self.full_frame_imgsz) < 32:
            raise ValueError(f"full_frame_imgsz must be >= 32, got {self.full_frame_imgsz}")
        if not 0 < self.merge_iou <= 1:
            raise ValueError(f"merge_iou must be in (0, 1], got {self.merge_iou}")
        object.__setattr__(self, "tile_px", int(self.tile_px))
        object.__setattr__(self, "overlap_px", int(self.overlap_px))
        object.__setattr__(self, "full_frame_imgsz", int(self.full_frame_imgsz))


def _starts(length_px: int, tile_px: int, overlap_px: int) -> list[int]:
    """Tile start offsets along one axis: steps of ``tile - overlap``, the last flush with the edge."""
    if length_px <= tile_px:
        return [0]
    step = tile_px - overlap_px
    n = math.ceil((length_px - overlap_px) / step)
    starts = [min(i * step, length_px - tile_px) for i in range(n)]
    return sorted(set(starts))


def tile_grid(width_px: int, height_px: int, tile_px: int = TileConfig.tile_px,
              overlap_px: int = TileConfig.overlap_px) -> list[tuple[int, int, int, int]]:
    """Tiles ``(x0, y0, x1, y1)`` (x1/y1 exclusive) covering the image, row-major.

    Neighbours overlap by at least ``overlap_px``; the last column/row is flush with the
    right/bottom edge (its overlap is larger), the same layout as SAHI's slicer. An image
    side shorter than ``tile_px`` gives tiles as long as that side. 3840x2160 at 640/128
    gives 8 x 4 = 32 tiles.
    """
    if width_px <= 0 or height_px <= 0:
        raise ValueError(f"image size must be positive, got {width_px}x{height_px}")
    if not 0 <= overlap_px < tile_px:
        raise ValueError(f"overlap_px must be in [0, tile_px), got {overlap_px} for tile_px {tile_px}")
    xs = _starts(int(width_px), int(tile_px), int(overlap_px))
    ys = _starts(int(height_px), int(tile_px), int(overlap_px))
    return [(x, y, min(x + tile_px, width_px), min(y + tile_px, height_px)) for y in ys for x in xs]


def fits_in_tile(xyxy_px, grid: list[tuple[int, int, int, int]]) -> bool:
    """True when the box lies entirely inside at least one tile of ``grid``."""
    x0, y0, x1, y1 = (float(v) for v in xyxy_px)
    return any(x0 >= tx0 and y0 >= ty0 and x1 <= tx1 and y1 <= ty1 for tx0, ty0, tx1, ty1 in grid)


def _clip_boxes(boxes: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Boxes (..., 4) clipped to regions (..., 4); a box outside its region becomes empty."""
    lo = np.maximum(boxes[..., :2], region[..., :2])
    hi = np.maximum(np.minimum(boxes[..., 2:], region[..., 2:]), lo)
    return np.concatenate([lo, hi], axis=-1)


def cut_by_edge(xyxy_px: np.ndarray, regions: np.ndarray, image_size: tuple[int, int], margin_px: float) -> np.ndarray:
    """Which boxes touch an inner edge of the region (tile) that produced them, (n,) bool.

    ``regions`` (n, 4) is each detection's tile; an edge that is also the image border
    does not cut anything (the person is cut by the frame itself, for every tile alike).
    """
    w, h = image_size
    b, r = np.asarray(xyxy_px, float).reshape(-1, 4), np.asarray(regions, float).reshape(-1, 4)
    left = (r[:, 0] > 0) & (b[:, 0] <= r[:, 0] + margin_px)
    top = (r[:, 1] > 0) & (b[:, 1] <= r[:, 1] + margin_px)
    right = (r[:, 2] < w) & (b[:, 2] >= r[:, 2] - margin_px)
    bottom = (r[:, 3] < h) & (b[:, 3] >= r[:, 3] - margin_px)
    return left | top | right | bottom


def merge_detections(dets: PoseDetections, regions: np.ndarray, scales: np.ndarray, image_size: tuple[int, int],
                     cfg: TileConfig) -> PoseDetections:
    """Merge one frame's detections from all tiles and passes into one per person.

    ``dets`` are in frame coordinates with ``source`` set per detection (``"tile:i"`` or
    ``"full"``); ``regions`` (n, 4) the tile each came from; ``scales`` (n,) the model
    input pixels per frame pixel of that pass (a 640 tile at imgsz 640 is 1.0, a 4K
    full-frame pass at 1280 is 1/3).

    Detections from different sources are grouped when they are the same person (see
    ``TileConfig``). Each group keeps the detection that saw the person most whole: not
    cut by a tile edge first, then the finer resolution, then (for cut ones) the larger
    box, then the score. Its box, score and keypoints are kept as they are (keypoints are
    never averaged across tiles, a cut view's guesses would pull them off); when every
    member is cut, the box is the union of the members' boxes. The kept detection's
    ``source`` lists all members, e.g. ``"tile:3+tile:4"``.
    """
    n = len(dets)
    if n == 0:
        return dets
    boxes = dets.xyxy_px
    cut = cut_by_edge(boxes, regions, image_size, cfg.edge_margin_px)
    area = np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 0, None)
    # lexsort: last key is primary. Best first: whole, finer scale, bigger box when cut, score.
    order = np.lexsort((-dets.score, -np.where(cut, area, 0.0), -np.round(np.asarray(scales, float), 6), cut))
    bi, bj = boxes[:, None, :], boxes[None, :, :]
    iou = box_iou(bi, bj)
    # Where the two tiles overlap both saw the same pixels, so a cut view agrees with
    # the other view there even when the whole boxes differ.
    reg = np.asarray(regions, float)
    shared = np.concatenate([np.maximum(reg[:, None, :2], reg[None, :, :2]),
                             np.minimum(reg[:, None, 2:], reg[None, :, 2:])], axis=-1)
    iou_shared = box_iou(_clip_boxes(bi, shared), _clip_boxes(bj, shared))
    either_cut = cut[:, None] | cut[None, :]
    same = (iou >= cfg.merge_iou) | (either_cut & (iou_shared >= cfg.merge_iou))
    src = dets.source
    np.fill_diagonal(same, False)

    taken = np.zeros(n, bool)
    keep: list[int] = []
    new_boxes: list[np.ndarray] = []
    new_src: list[str] = []
    for i in order:
        if taken[i]:
            continue
        members = [i]
        taken[i] = True
        seen_sources = {src[i]}
        for j in order:
            # A tile holds one person once (the model's NMS saw to that), so a second
            # detection from a source already in the group joins only when it is a
            # fragment cut by its tile edge (a tile can see the person whole and, at its
            # border, a piece of the same person again).
            if not taken[j] and same[i, j] and (src[j] not in seen_sources or cut[j]):
                members.append(j)
                taken[j] = True
                seen_sources.add(src[j])
        keep.append(i)
        box = boxes[i].copy()
        if cut[members].all() and len(members) > 1:
            mb = boxes[members]
            box = np.array([mb[:, 0].min(), mb[:, 1].min(), mb[:, 2].max(), mb[:, 3].max()])
        new_boxes.append(box)
        new_src.append("+".join(sorted(seen_sources, key=_source_key)))
    out = dets.select(np.array(keep, dtype=np.int64))
    return PoseDetections(np.array(new_boxes).reshape(-1, 4), out.score, out.kpt_xy_px, out.kpt_conf,
                          out.track_id, tuple(new_src))


def _source_key(s: str) -> tuple[int, int]:
    """Sort "tile:2" before "tile:10" (and "tile:2:b0:s1" by its tile number) and "full" last."""
    kind, _, rest = s.partition(":")
    idx = rest.partition(":")[0]
    return (1, 0) if kind == "full" else (0, int(idx) if idx.isdigit() else 0)
