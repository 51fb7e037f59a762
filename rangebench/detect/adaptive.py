"""Range-adaptive tile layout: tiles whose scale follows the camera pose row by row.

From the pose, every image row has an expected pixel height of a standing person whose
feet are on the ground there (``camera.person_height_per_row``). Each row gets the
smallest scale of a small fixed set that lifts that height into the detector's reliable
band (``curve.ReliableBand``); rows at or above the horizon, beyond ``max_range_m`` or
where even the largest scale cannot reach the band's 0.5 height are not swept. Runs of
rows with one scale form bands; a band's tiles are ``imgsz / scale`` frame pixels wide,
reach up by the person height at the band's top row (so a person whose feet are in the
band is whole in it, which makes neighbouring bands overlap), overlap sideways by
``WIDTH_FRACTION`` of the expected person height (a person is narrower than tall) and,
where a band needs more than one tile row, vertically by the person height. A band's
tile rows are as few and as short as model inputs up to ``MAX_INPUT_H`` tall allow
(input heights multiples of ``HEIGHT_STEP``), so all scales share a few input shapes of
one dynamic export and fill the same batches.

Pure numpy; the sweep (``detect.sweep``) runs a ``TileLayout``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, field
from typing import Callable, Sequence

import numpy as np

from rangebench.camera import RowHeights, person_height_per_row
from rangebench.detect.curve import ReliableBand
from rangebench.detect.tiling import TileConfig, _starts, tile_grid
from rangebench.types import CameraModel, CameraPose

log = logging.getLogger(__name__)

GOALS = ("speed", "range")
TILINGS = ("uniform", "adaptive")
DEFAULT_SCALES = (0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0)
SCALE_LIMITS = (0.25, 4.0)
STRIDE = 32  # model input sides are multiples of it
HEIGHT_STEP = 128  # a band's model input height is a multiple of it: at most 8 input heights
MAX_INPUT_H = 1024  # the tallest model input of a band's tile row
WIDTH_FRACTION = 0.6  # sideways tile overlap per expected person height


@dataclass(frozen=True)
class AdaptiveConfig:
    """How the adaptive layout is made. ``goal``: ``speed`` (uniform's range at the least
    compute: scales <= 1) or ``range`` (the furthest range at <= ``budget_ratio`` x
    uniform's model input area per frame; see ``adaptive_layout``). The default 1.2 keeps
    the sweep time within 1.25x uniform's: upsampled, thin tiles cost more time per input
    pixel than the uniform grid's (resizing, fuller use of fewer shapes; measured ~4-12%).
    ``max_range_m``: rows whose ground lies beyond it are not swept (None: no limit).
    ``scales``: the allowed tile scales (model pixels per frame pixel), within [0.25, 4].
    ``person_height_m``: the standing person the layout is made for; ``ground_z_m``: the
    ground plane height. ``n_columns``: columns sampled per row."""

    goal: str = "speed"
    max_range_m: float | None = None
    scales: tuple[float, ...] = DEFAULT_SCALES
    budget_ratio: float = 1.2
    person_height_m: float = 1.75
    ground_z_m: float = 0.0
    n_columns: int = 5

    def __post_init__(self):
        from rangebench.errors import RangebenchError

        if self.goal not in GOALS:
            raise RangebenchError(f"--adaptive-goal: expected speed or range, got {self.goal!r}")
        if self.max_range_m is not None and not float(self.max_range_m) > 0:
            raise RangebenchError(f"--max-range-m: expected > 0, got {self.max_range_m}")
        s = tuple(sorted({float(v) for v in self.scales}))
        if not s or s[0] < SCALE_LIMITS[0] or s[-1] > SCALE_LIMITS[1]:
            raise RangebenchError(f"adaptive scales must lie in [{SCALE_LIMITS[0]}, {SCALE_LIMITS[1]}], got {list(s)}")
        if not self.budget_ratio > 0 or not self.person_height_m > 0:
            raise RangebenchError("budget_ratio and person_height_m must be > 0")
        object.__setattr__(self, "scales", s)

    def allowed_scales(self) -> tuple[float, ...]:
        """The speed goal never upsamples (uniform is 1x): only scales <= 1."""
        if self.goal == "speed":
            return tuple(v for v in self.scales if v <= 1.0) or (self.scales[0],)
        return self.scales


@dataclass(frozen=True)
class Band:
    """Foot rows ``[row0, row1)`` swept at ``scale``; its tiles cover image rows
    ``[y0, y1)``, are ``tile_px`` frame pixels wide (and as tall, or less in a band
    thinner than that) and overlap by at least ``overlap_px``."""

    index: int
    row0: int
    row1: int
    y0: int
    y1: int
    scale: float
    tile_px: int
    overlap_px: int
    height_min_px: float
    height_max_px: float
    range_min_m: float
    range_max_m: float


@dataclass(frozen=True)
class Skipped:
    """Foot rows ``[row0, row1)`` no band sweeps, and why."""

    row0: int
    row1: int
    reason: str


@dataclass(frozen=True)
class TileLayout:
    """The tiles of one frame: ``tiles`` (n, 4) int xyxy frame pixels, each with its
    ``tile_band`` and ``tile_scale`` (model px per frame px); the ``bands``, the
    ``skipped`` foot rows, whether the full-frame pass runs, and ``mode``
    (``uniform`` or ``adaptive``)."""

    mode: str
    tiles: np.ndarray
    tile_band: np.ndarray
    tile_scale: np.ndarray
    full_frame: bool
    bands: tuple[Band, ...] = ()
    skipped: tuple[Skipped, ...] = ()
    note: str = ""

    def source(self, i: int) -> str:
        """Provenance label of tile ``i``: ``tile:i`` (uniform) or ``tile:i:b<band>:s<scale>``."""
        if self.mode == "uniform":
            return f"tile:{i}"
        return f"tile:{i}:b{int(self.tile_band[i])}:s{float(self.tile_scale[i]):g}"

    def input_hw(self, i: int, imgsz: int) -> tuple[int, int]:
        """Model input (h, w) of tile ``i``: its sides times its scale, padded up to the
        model stride; at most ``imgsz`` wide and ``max(imgsz, MAX_INPUT_H)`` tall."""
        x0, y0, x1, y1 = self.tiles[i]
        s = float(self.tile_scale[i])
        return (min(max(imgsz, MAX_INPUT_H), -(-round((y1 - y0) * s) // STRIDE) * STRIDE),
                min(imgsz, -(-round((x1 - x0) * s) // STRIDE) * STRIDE))

    def cost(self, imgsz: int, size: tuple[int, int], full_frame_imgsz: int) -> float:
        """Model input area per frame in units of one imgsz x imgsz tile (a thin band's
        shorter tiles and the full-frame pass count by their area)."""
        c = sum(h * w for h, w in (self.input_hw(i, imgsz) for i in range(len(self.tiles)))) / float(imgsz * imgsz)
        if self.full_frame:
            c += full_frame_cost(size, full_frame_imgsz, imgsz)
        return c

    def summary(self) -> dict:
        """JSON-plain description (for the eval manifest)."""
        return {"mode": self.mode, "n_tiles": int(len(self.tiles)), "full_frame": bool(self.full_frame),
                "bands": [asdict(b) for b in self.bands], "skipped_rows": [asdict(s) for s in self.skipped],
                "note": self.note}


def full_frame_cost(size: tuple[int, int], full_frame_imgsz: int, imgsz: int, stride: int = 32) -> float:
    """The full-frame pass in tile units: its padded input area over imgsz^2."""
    w, h = size
    side = min(full_frame_imgsz, -(-max(w, h) // stride) * stride)
    s = side / max(w, h)
    iw, ih = (math.ceil(round(v * s) / stride) * stride for v in (w, h))
    return iw * ih / float(imgsz * imgsz)


def uniform_layout(width_px: int, height_px: int, tile_cfg: TileConfig, imgsz: int, note: str = "") -> TileLayout:
    """Today's grid as a ``TileLayout`` (``tile_grid`` + the full-frame pass rule)."""
    grid = tile_grid(width_px, height_px, tile_cfg.tile_px, tile_cfg.overlap_px)
    single = len(grid) == 1 and grid[0] == (0, 0, width_px, height_px)
    return TileLayout("uniform", np.array(grid, int).reshape(-1, 4), np.zeros(len(grid), int),
                      np.full(len(grid), imgsz / tile_cfg.tile_px), bool(tile_cfg.full_frame and not single), note=note)


def row_scales(rows: RowHeights, band: ReliableBand, scales: Sequence[float], max_range_m: float | None,
               near_scale: float | None, target_px: float | None = None) -> tuple[np.ndarray, list[str | None]]:
    """Per foot row: the chosen scale (NaN = not swept) and, for unswept rows, why.

    The smallest allowed scale s with s * height >= ``target_px`` (default
    ``band.lo_px``); failing that the largest scale when it still lifts the person to
    ``band.cut_px``. ``near_scale``: the full-frame pass's scale; rows whose person is
    above ``band.hi_px`` even at the smallest scale and reliable in that pass are left
    to it."""
    target = band.lo_px if target_px is None else float(target_px)
    ss = np.array(sorted(scales), float)
    h, hmax = rows.height_px, rows.height_max_px
    H = len(h)
    horizon = ~rows.ground_hit | ~np.isfinite(h)
    far = np.zeros(H, bool) if max_range_m is None else (~horizon & (rows.range_min_m > max_range_m))
    near = np.zeros(H, bool) if near_scale is None else (h * ss[0] > band.hi_px) & (h * near_scale >= band.lo_px)
    with np.errstate(invalid="ignore"):
        ok = ss[None, :] * np.nan_to_num(h)[:, None] >= target  # (H, n_scales)
    first = np.where(ok.any(axis=1), ss[np.argmax(ok, axis=1)], np.nan)
    fallback = np.where(ss[-1] * np.nan_to_num(hmax) >= band.cut_px, ss[-1], np.nan)
    s_arr = np.where(np.isfinite(first), first, fallback)
    dropped = horizon | far | near
    s_arr[dropped] = np.nan
    why: list[str | None] = [None] * H
    for v in np.flatnonzero(~np.isfinite(s_arr)):
        why[v] = ("above the horizon" if horizon[v] else f"ground beyond {max_range_m:.0f} m" if far[v]
                  else "near: the full-frame pass covers it" if near[v]
                  else f"unreachable: a person is < {band.cut_px:.0f} px even at {ss[-1]:g}x")
    return s_arr, why


def _runs(values: list) -> list[tuple[int, int, object]]:
    """Maximal runs ``(start, stop, value)`` of equal consecutive values."""
    out, start = [], 0
    for i in range(1, len(values) + 1):
        if i == len(values) or values[i] != values[start]:
            out.append((start, i, values[start]))
            start = i
    return out


def _band_tiles(width_px: int, height_px: int, y0: int, y1: int, tile_w: int, tile_h: int,
                overlap_at: Callable[[int], int]) -> list[tuple]:
    """Tiles ``tile_w`` x ``tile_h`` covering image rows [y0, y1) across the full width.
    Tile rows are stepped from the top; each overlaps the next (and its own tiles
    overlap sideways) by ``overlap_at(row)``, the expected person height at its bottom
    row (at most half a tile); the last row is flush with y1."""
    tw, th = min(tile_w, width_px), min(tile_h, height_px)
    y_last = max(0, min(y1 - th, height_px - th))
    ys, y = [], max(0, y0)
    while y < y_last:
        ys.append(y)
        y += th - min(overlap_at(y + th), th // 2)
    ys.append(y_last)
    out = []
    for y in ys:
        xs = _starts(width_px, tw, min(int(math.ceil(WIDTH_FRACTION * overlap_at(y + th))), tw // 2))
        out += [(x, y, x + tw, y + th) for x in xs]
    return out


def _tile_height(band_px: int, scale: float, overlap_px: int, imgsz: int) -> int:
    """Frame pixels of a band's tile rows: as few rows as model inputs up to
    ``MAX_INPUT_H`` tall allow, each as short as covering the band needs (input heights
    multiples of ``HEIGHT_STEP``). A band a little taller than one square tile gets one
    row of taller tiles instead of a second, mostly redundant row; a thin band gets
    shorter ones (the model's cost per input pixel is flat over these shapes: 15.3-17.9
    ms per 640x640 on a 2-core Xeon, OpenVINO bf16, heights 128-896)."""
    max_h = max(imgsz, MAX_INPUT_H) / scale
    ov = min(overlap_px, int(max_h) // 2)
    n = max(1, math.ceil((band_px - ov) / (max_h - ov)))
    need = (band_px + (n - 1) * ov) / n
    return int(math.ceil(math.ceil(need * scale / HEIGHT_STEP) * HEIGHT_STEP / scale))


def build_layout(rows: RowHeights, scale_of_row: np.ndarray, why: list[str | None], width_px: int,
                 imgsz: int, full_frame: bool) -> TileLayout:
    """Bands and tiles from per-row scales (``row_scales``). ``full_frame``: the pass is
    allowed; it runs when some person is too tall for the tiles to hold whole."""
    H = len(scale_of_row)
    keys = [("s", float(s)) if np.isfinite(s) else ("x", why[v]) for v, s in enumerate(scale_of_row)]
    hmax_row = np.nan_to_num(rows.height_max_px)
    bands, skipped, tiles, tb, ts = [], [], [], [], []
    for r0, r1, (kind, val) in _runs(keys):
        if kind == "x":
            skipped.append(Skipped(r0, r1, str(val)))
            continue
        s = float(val)
        hmin = float(np.nanmin(rows.height_min_px[r0:r1]))
        hmax = float(np.nanmax(rows.height_max_px[r0:r1]))
        y0 = max(0, int(math.floor(r0 - 1.1 * hmax_row[r0])))  # the head of a person at the top row
        y1 = min(H, int(math.ceil(r1 + 0.05 * hmax + 2)))  # feet a little below the bottom row

        def overlap_at(row, r0=r0, r1=r1):
            return int(math.ceil(1.05 * hmax_row[min(max(row, r0), r1 - 1)]))

        tile_px = max(STRIDE, int(round(imgsz / s)))
        tile_h = _tile_height(y1 - y0, s, overlap_at(y1), imgsz)
        k = len(bands)
        band_tiles = _band_tiles(width_px, H, y0, y1, tile_px, tile_h, overlap_at)
        bands.append(Band(k, r0, r1, y0, y1, s, tile_px, min(overlap_at(r1), tile_px // 2), hmin, hmax,
                          float(np.nanmin(rows.range_min_m[r0:r1])), float(np.nanmax(rows.range_max_m[r0:r1]))))
        tiles += band_tiles
        tb += [k] * len(band_tiles)
        ts += [s] * len(band_tiles)
    # The full-frame pass is for people a tile cannot hold whole: rows left to it, or a
    # band whose people (at its scale) are taller than half a tile (its overlap cap).
    needed = any(sk.reason.startswith("near") for sk in skipped) or any(
        b.height_max_px * b.scale > 0.5 * imgsz for b in bands)
    return TileLayout("adaptive", np.array(tiles, int).reshape(-1, 4), np.array(tb, int), np.array(ts, float),
                      bool(full_frame and needed), tuple(bands), tuple(skipped))


def adaptive_layout(cam: CameraModel, pose: CameraPose, band: ReliableBand, cfg: AdaptiveConfig,
                    tile_cfg: TileConfig, imgsz: int) -> TileLayout:
    """The adaptive layout of one frame seen from ``pose``.

    ``range`` goal: when the layout needs more than ``cfg.budget_ratio`` x the model
    inputs of the uniform grid (``tile_cfg``), people are lifted only to just above the
    band's 0.5 height and only out to the largest range limit that fits; beyond it rows
    are swept as the speed goal sweeps them; ``note`` says so."""
    rows = person_height_per_row(cam, pose, cfg.person_height_m, cfg.ground_z_m, cfg.n_columns)
    size = (cam.width_px, cam.height_px)
    near = None
    if tile_cfg.full_frame:
        near = min(tile_cfg.full_frame_imgsz, max(size)) / max(size)
    scales = cfg.allowed_scales()

    def policy(max_range, target, allowed):
        return row_scales(rows, band, allowed, max_range, near, target)

    def make(s_row, why):
        return build_layout(rows, s_row, why, cam.width_px, imgsz, tile_cfg.full_frame)

    def cost(lay):
        return lay.cost(imgsz, size, tile_cfg.full_frame_imgsz)

    layout = make(*policy(cfg.max_range_m, None, scales))
    if cfg.goal != "range":
        return layout
    budget = cfg.budget_ratio * cost(uniform_layout(*size, tile_cfg, imgsz))
    if cost(layout) <= budget:
        return layout
    # Over budget: far people are lifted only to just above the curve's 0.5 height, and
    # only out to a range limit L; beyond L rows are swept as the speed goal would
    # (scales <= 1). The largest L within budget wins (L at the nearest row is the
    # speed layout itself, which is within budget).
    target = min(band.lo_px, 1.03 * band.cut_px)
    s_full, why_full = policy(cfg.max_range_m, target, scales)
    s_fast, why_fast = policy(cfg.max_range_m, None, tuple(v for v in scales if v <= 1.0) or scales[:1])
    finite = rows.range_m[np.isfinite(rows.range_m)]
    top = float(min(cfg.max_range_m or np.inf, finite.max()))
    for limit in np.geomspace(top, float(finite.min()), 40):
        inner = np.nan_to_num(rows.range_m, nan=np.inf) <= limit
        s_row = np.where(inner, s_full, s_fast)
        why = [wf if i else ws for i, wf, ws in zip(inner, why_full, why_fast)]
        layout = make(s_row, why)
        if cost(layout) <= budget:
            break
    note = (f"within {cfg.budget_ratio:g}x the uniform grid's model inputs: people lifted to {target:.0f} px "
            f"(not {band.lo_px:.0f}) out to {limit:.0f} m, scales <= 1 beyond")
    return TileLayout(layout.mode, layout.tiles, layout.tile_band, layout.tile_scale, layout.full_frame,
                      layout.bands, layout.skipped, note)


@dataclass
class AdaptiveTiler:
    """Per-frame layouts for a sweep: ``layout(frame_index)`` from the frame's pose, or the
    uniform grid (with one warning per tiler, through ``warn``) when the frame has none.
    ``pose_of(frame_index)`` returns a ``CameraPose`` or None."""

    camera: CameraModel
    pose_of: Callable[[int], CameraPose | None]
    band: ReliableBand
    cfg: AdaptiveConfig
    tile_cfg: TileConfig
    imgsz: int
    warn: Callable[[str], None] = log.warning
    n_fallback: int = 0
    n_adaptive: int = 0
    n_tiles: int = 0
    first: dict = field(default_factory=dict)
    _cache: dict = field(default_factory=dict, repr=False)

    def layout(self, frame_index: int) -> TileLayout:
        """The frame's layout (computed once per frame; counted in ``summary``)."""
        f = int(frame_index)
        if f not in self._cache:
            lay = self._layout(f)
            self.n_tiles += len(lay.tiles)
            self._cache[f] = lay
        return self._cache[f]

    def _layout(self, frame_index: int) -> TileLayout:
        pose = self.pose_of(frame_index)
        size = (self.camera.width_px, self.camera.height_px)
        if pose is None:
            self.n_fallback += 1
            if self.n_fallback == 1:
                self.warn(f"frame {frame_index} has no camera pose: --tiling adaptive falls back to the uniform grid "
                          "for frames without one")
            return uniform_layout(*size, self.tile_cfg, self.imgsz, note="no camera pose: uniform grid")
        lay = adaptive_layout(self.camera, pose, self.band, self.cfg, self.tile_cfg, self.imgsz)
        self.n_adaptive += 1
        if not self.first or frame_index < self.first["frame"]:  # the first frame, in whatever order laid out
            self.first = dict(lay.summary(), frame=int(frame_index))
        return lay

    def summary(self) -> dict:
        """What the manifest says about the layouts used."""
        n = self.n_adaptive + self.n_fallback
        return {"tiling": "adaptive", "config": asdict(self.cfg), "reliable_band": asdict(self.band),
                "frames_adaptive": self.n_adaptive, "frames_uniform_fallback": self.n_fallback,
                "mean_tiles_per_frame": round(self.n_tiles / n, 2) if n else None, "first_layout": self.first}


def tiler_for(weights, imgsz: int, camera: CameraModel, poses: Sequence[CameraPose] | None, cfg: AdaptiveConfig,
              tile_cfg: TileConfig, warn: Callable[[str], None] = log.warning) -> AdaptiveTiler:
    """An ``AdaptiveTiler`` for a model's ``weights`` (path) at ``imgsz``: the reliable
    band from the curve of those weights (measured by ``rangebench detector-curve``, else
    the shipped one), poses indexed by frame (None, or a missing/NaN entry: that frame
    falls back to the uniform grid)."""
    from pathlib import Path

    from rangebench.detect.curve import band_from_document, find_curve, model_sha256

    doc, where = find_curve(model_sha256(Path(weights)))
    band = band_from_document(doc, where)

    def pose_of(f: int) -> CameraPose | None:
        if poses is None or not 0 <= f < len(poses):
            return None
        p = poses[f]
        return p if p is not None and np.isfinite(p.position_m).all() else None

    return AdaptiveTiler(camera, pose_of, band, cfg, tile_cfg, imgsz, warn=warn)
