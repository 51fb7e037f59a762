"""Whether each character fitted inside one tile of the layout the sweep actually used.

A near person taller than a tile can only be found by the full-frame pass; the share of
a character's visible frames where its ground-truth box lies inside at least one swept
tile is ``fits_in_tile_fraction`` of its row. It is computed here, at eval time, against
the uniform grid of the eval's ``TileConfig`` (tile and overlap) or each frame's adaptive
layout: a value baked into ground truth at place time could only know the default grid.
A ``fits_in_tile`` field that older run folders carry in ``ground_truth.json`` is ignored.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from rangebench.detect.tiling import fits_in_tile, tile_grid

TilesOf = Callable[[int], Sequence[tuple[int, int, int, int]]]


def swept_tiles(width_px: int, height_px: int, tile_cfg, tiler=None) -> TilesOf:
    """frame index -> the tiles ``(x0, y0, x1, y1)`` swept on it: ``tiler``'s layout of
    the frame (adaptive), else the uniform grid of ``tile_cfg`` (a ``TileConfig``)."""
    if tiler is not None:
        return lambda f: [tuple(int(v) for v in t) for t in tiler.layout(int(f)).tiles]
    grid = tile_grid(width_px, height_px, tile_cfg.tile_px, tile_cfg.overlap_px)
    return lambda f: grid


def _xyxy(bbox) -> tuple[float, float, float, float]:
    x, y, w, h = (float(v) for v in bbox)
    return x, y, x + w, y + h


def with_fits_in_tile(rows: list[dict], gt, matches: dict, tiles_of: TilesOf) -> list[dict]:
    """``rows`` (one per ``(sequence, character_id)``) with ``fits_in_tile_fraction`` over
    the frames of ``matches`` (frame -> ``FrameMatch``, the annotations visible in each)
    where the character's COCO box fits in a tile of ``tiles_of(frame)``; rows of no
    matched annotation (a protocol without per-frame ground truth) keep NaN."""
    fits: dict[tuple[int, int], list[bool]] = {}
    for f in sorted(matches):
        tiles = tiles_of(f)
        for ai in matches[f].ann_idx:
            a = gt.annotations[int(ai)]
            key = (int(a.get("sequence", 0)), int(a.get("character_id", 0)))
            fits.setdefault(key, []).append(fits_in_tile(_xyxy(a["bbox"]), tiles))
    out = []
    for r in rows:
        got = fits.get((int(r["sequence"]), int(r["character_id"])))
        out.append({**r, "fits_in_tile_fraction": float(np.mean(got)) if got else math.nan})
    return out
