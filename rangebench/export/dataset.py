"""``rangebench export``: crops of a run's composite frames as a pose training set, labelled
from the run's ground truth (``docs/export.md``).

Positives are crops around a person, placed at random so that the person's box lies
inside (every other person the crop shows is labelled too); a crop that would cut a
person (less than ``min_inside`` of their box inside) is drawn again, then dropped, so
no label is a sliver and no person goes unlabelled. Negatives are crops that touch no
person. Crops keep the frame's scale unless ``scale`` says otherwise, so a 320 px crop
at scale 1 shows people at the size a 320 px sweep tile shows them to the model.
Splits are whole sequences (or whole runs), never frames of one sequence in both.
"""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from rangebench import poseset as F
from rangebench import progress
from rangebench.errors import RangebenchError, field_error, file_error
from rangebench.runfolder import load_run
from rangebench.runio import file_sha256, git_revision, to_json, write_json_atomic

SPLIT_BY = ("sequence", "run")
_TRIES = 12  # random placements tried per crop before it is dropped
_NEG_PER_FRAME = 4  # negative candidates drawn per frame (sampled down to --negatives)


@dataclass(frozen=True)
class ExportConfig:
    """What to export. ``tile_px``: crop side in frame pixels (0: whole frames).
    ``scale``: output pixels per frame pixel. ``height_px``: (lo, hi) box height in
    output pixels a person needs for a crop to be made around them (others in the crop
    are labelled whatever their height). ``negatives``: below 1 the fraction of all
    exported images that show nobody, else their number. ``max_tiles``: cap on all
    images. ``frame_stride``: every n-th frame. ``series``: only people of these series
    (``avatar``, ``real cutout``, ...) are exported, and no crop shows anyone else.
    ``split_by``/``val_fraction``: which whole sequences (or runs) go to ``val``.
    ``min_inside``: share of a person's box a crop must hold to label them."""

    format: str = "yolo-pose"
    tile_px: int = 320
    scale: float = 1.0
    height_px: tuple[float, float] = (0.0, math.inf)
    negatives: float = 0.2
    max_tiles: int | None = None
    frame_stride: int = 1
    series: tuple[str, ...] | None = None
    split_by: str = "sequence"
    val_fraction: float = 0.2
    seed: int = 0
    min_inside: float = 0.6
    jpeg_quality: int = 95

    def __post_init__(self):
        if self.format not in F.FORMATS:
            raise field_error("format", f"expected one of {', '.join(F.FORMATS)}, got {self.format!r}")
        if self.tile_px < 0 or 0 < self.tile_px < 32:
            raise field_error("tile", f"expected 0 (whole frames) or >= 32 px, got {self.tile_px}")
        if not 0.05 <= self.scale <= 8:
            raise field_error("scale", f"expected 0.05-8, got {self.scale}")
        lo, hi = self.height_px
        if not 0 <= lo < hi:
            raise field_error("height-px", f"expected 0 <= LO < HI, got {lo},{hi}")
        if self.negatives < 0 or (self.negatives >= 1 and self.negatives != int(self.negatives)):
            raise field_error("negatives", f"expected a fraction below 1 or a whole number, got {self.negatives}")
        if self.max_tiles is not None and self.max_tiles < 1:
            raise field_error("max-tiles", f"expected >= 1, got {self.max_tiles}")
        self._check_sampling()

    def _check_sampling(self) -> None:
        if self.frame_stride < 1:
            raise field_error("frame-stride", f"expected >= 1, got {self.frame_stride}")
        if self.split_by not in SPLIT_BY:
            raise field_error("split-by", f"expected one of {', '.join(SPLIT_BY)}, got {self.split_by!r}")
        if not 0 <= self.val_fraction < 1:
            raise field_error("val-fraction", f"expected 0 <= f < 1, got {self.val_fraction}")
        if not 0 < self.min_inside <= 1:
            raise field_error("min-inside", f"expected 0 < f <= 1, got {self.min_inside}")


@dataclass(frozen=True)
class Crop:
    """One image to write: run index, frame, crop ``(x0, y0, side_w, side_h)`` in frame pixels,
    the split and the ground-truth annotation indices it labels."""

    run: int
    frame: int
    xywh: tuple[int, int, int, int]
    split: str
    anns: tuple[int, ...]

    @property
    def stem(self) -> str:
        return f"r{self.run}_f{self.frame:06d}_x{self.xywh[0]}_y{self.xywh[1]}"


class _Frame:
    """A frame's people: boxes (n, 4) xyxy and whether each may be exported."""

    def __init__(self, gt, frame: int, cfg: ExportConfig):
        self.idx, self.xyxy, _, _ = gt.frame_arrays(frame)
        anns = [gt.annotations[i] for i in self.idx]
        self.allowed = np.array([cfg.series is None or a.get("series", a.get("source")) in cfg.series
                                 for a in anns], bool)
        h = (self.xyxy[:, 3] - self.xyxy[:, 1]) * cfg.scale
        self.target = self.allowed & (h >= cfg.height_px[0]) & (h <= cfg.height_px[1])


def _inside_fraction(xyxy: np.ndarray, x0: float, y0: float, w: float, h: float) -> np.ndarray:
    """Share of each box's area inside the crop (n,)."""
    ix = np.clip(np.minimum(xyxy[:, 2], x0 + w) - np.maximum(xyxy[:, 0], x0), 0, None)
    iy = np.clip(np.minimum(xyxy[:, 3], y0 + h) - np.maximum(xyxy[:, 1], y0), 0, None)
    area = np.maximum((xyxy[:, 2] - xyxy[:, 0]) * (xyxy[:, 3] - xyxy[:, 1]), 1e-9)
    return ix * iy / area


def _crop_ok(fr: _Frame, x0: int, y0: int, side: tuple[int, int], cfg: ExportConfig) -> tuple[int, ...] | None:
    """Annotation indices a crop labels, or None when it cuts a person or shows one not exported."""
    frac = _inside_fraction(fr.xyxy, x0, y0, *side)
    touched = frac > 0
    if np.any(touched & ~fr.allowed) or np.any(touched & (frac < cfg.min_inside)):
        return None
    return tuple(int(fr.idx[i]) for i in np.nonzero(touched)[0])


def _place_around(box, side: int, limit: int, rng) -> int:
    """A random crop start along one axis that holds ``box`` (lo, hi) when it fits."""
    lo = max(0, math.ceil(box[1]) - side)
    hi = min(limit - side, math.floor(box[0]))
    if hi < lo:  # wider than the crop or at the edge: centre it
        return int(np.clip(round((box[0] + box[1]) / 2 - side / 2), 0, limit - side))
    return int(rng.integers(lo, hi + 1))


def _frame_crops(fr: _Frame, size: tuple[int, int], cfg: ExportConfig, rng) -> tuple[list, list]:
    """(positive, negative) crops ``(x0, y0, anns)`` of one frame."""
    W, H = size
    s = cfg.tile_px
    if s == 0 or (s >= W and s >= H):
        whole = _crop_ok(fr, 0, 0, (W, H), cfg)
        if whole is None:
            return [], []
        return ([(0, 0, whole)], []) if fr.target.any() else ([], [(0, 0, whole)] if not whole else [])
    sw, sh = min(s, W), min(s, H)
    pos = []
    for i in np.nonzero(fr.target)[0]:
        b = fr.xyxy[i]
        for _ in range(_TRIES):
            x0, y0 = _place_around(b[[0, 2]], sw, W, rng), _place_around(b[[1, 3]], sh, H, rng)
            anns = _crop_ok(fr, x0, y0, (sw, sh), cfg)
            if anns is not None and int(fr.idx[i]) in anns:
                pos.append((x0, y0, anns))
                break
    neg = []
    for _ in range(_TRIES * _NEG_PER_FRAME):
        x0, y0 = int(rng.integers(0, W - sw + 1)), int(rng.integers(0, H - sh + 1))
        if not np.any(_inside_fraction(fr.xyxy, x0, y0, sw, sh) > 0):
            neg.append((x0, y0, ()))
            if len(neg) == _NEG_PER_FRAME:
                break
    return pos, neg


def _split_units(runs, cfg: ExportConfig, rng) -> set:
    """The units (run index, or (run index, sequence)) that go to ``val``."""
    units = sorted({i if cfg.split_by == "run" else (i, s[0]) for i, r in enumerate(runs) for s in r.sequences})
    if cfg.val_fraction == 0:
        return set()
    n_val = max(1, round(cfg.val_fraction * len(units)))
    if n_val >= len(units):
        what = "run" if cfg.split_by == "run" else "sequence"
        raise field_error("val-fraction", f"{len(units)} {what}(s) cannot be split into train and val by {what}: "
                                          f"export more {what}s, --split-by {'sequence' if what == 'run' else 'run'} "
                                          f"or --val-fraction 0")
    return {units[k] for k in rng.permutation(len(units))[:n_val]}


def _sequence_of(run, frame: int) -> int:
    for idx, a, b in run.sequences:
        if a <= frame < b:
            return idx
    return -1


def plan_crops(runs, cfg: ExportConfig) -> list[Crop]:
    """Every image to export, sampled with ``cfg.seed`` (the same seed, the same list)."""
    rng = np.random.default_rng(cfg.seed)
    val_units = _split_units(runs, cfg, rng)
    pos, neg = [], []
    for ri, run in enumerate(runs):
        size = (run.camera.width_px, run.camera.height_px)
        for f in range(0, run.n_frames, cfg.frame_stride):
            seq = _sequence_of(run, f)
            split = "val" if (ri if cfg.split_by == "run" else (ri, seq)) in val_units else "train"
            p, n = _frame_crops(_Frame(run.gt, f, cfg), size, cfg, rng)
            side = (min(cfg.tile_px or size[0], size[0]), min(cfg.tile_px or size[1], size[1]))
            pos += [Crop(ri, f, (x, y, *side), split, a) for x, y, a in p]
            neg += [Crop(ri, f, (x, y, *side), split, a) for x, y, a in n]
    return _sample(pos, neg, cfg, rng)


def _sample(pos: list[Crop], neg: list[Crop], cfg: ExportConfig, rng) -> list[Crop]:
    f = cfg.negatives
    n_pos = len(pos) if cfg.max_tiles is None else min(len(pos), round(cfg.max_tiles * (1 - f)) if f < 1
                                                        else max(cfg.max_tiles - int(f), 0))
    n_neg = int(f) if f >= 1 else round(n_pos * f / (1 - f))
    if cfg.max_tiles is not None:
        n_neg = min(n_neg, cfg.max_tiles - n_pos)
    take_p = sorted(rng.permutation(len(pos))[:n_pos].tolist())
    take_n = sorted(rng.permutation(len(neg))[:min(n_neg, len(neg))].tolist())
    out = [pos[i] for i in take_p] + [neg[i] for i in take_n]
    return sorted(out, key=lambda c: (c.run, c.frame, c.xywh))


def crop_instances(gt, crop: Crop, scale: float) -> list[F.Instance]:
    """The crop's labels in output pixels: boxes clipped to the crop, keypoints outside it unlabelled."""
    x0, y0, w, h = crop.xywh
    out = []
    for i in crop.anns:
        a = gt.annotations[i]
        bx, by, bw, bh = (float(v) for v in a["bbox"])
        box = np.clip([bx - x0, by - y0, bx + bw - x0, by + bh - y0], 0, [w, h, w, h]) * scale
        k = np.array(a["keypoints"], float).reshape(17, 3)
        k[:, :2] -= [x0, y0]
        off = (k[:, 2] <= 0) | (k[:, 0] < 0) | (k[:, 1] < 0) | (k[:, 0] >= w) | (k[:, 1] >= h)
        k[:, :2] *= scale
        k[off] = 0.0
        out.append(F.Instance(box, k))
    return out


def _out_side(crop: Crop, scale: float) -> tuple[int, int]:
    return max(1, round(crop.xywh[2] * scale)), max(1, round(crop.xywh[3] * scale))


def _write_image(path: Path, rgb: np.ndarray, crop: Crop, cfg: ExportConfig) -> None:
    import cv2

    x0, y0, w, h = crop.xywh
    img = rgb[y0:y0 + h, x0:x0 + w]
    ow, oh = _out_side(crop, cfg.scale)
    if (ow, oh) != (w, h):
        img = cv2.resize(img, (ow, oh), interpolation=cv2.INTER_AREA if cfg.scale < 1 else cv2.INTER_LINEAR)
    if not cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, cfg.jpeg_quality]):
        raise file_error(path, "could not write the image")


def _frames_of(run, frames: list[int]):
    """``(frame, rgb)`` for the wanted frames of a run, decoding each clip once."""
    from rangebench.video import iter_frames

    want = sorted(set(frames))
    for clip in run.clips:
        local = [f - clip.frame_offset for f in want if clip.frame_offset <= f < clip.frame_offset + clip.n_frames]
        if not local:
            continue
        keep = set(local)
        for i, rgb in iter_frames(clip.path, local[0], local[-1] + 1):
            if i in keep:
                yield i + clip.frame_offset, rgb


def _write_all(tmp: Path, runs, crops: list[Crop], cfg: ExportConfig) -> dict[str, list]:
    """Images and labels of every crop; returns the COCO image rows and instances per split."""
    coco: dict[str, list] = {"train": [[], []], "val": [[], []]}
    with progress.task("export crops", total=len(crops), unit="images") as bar:
        for ri, run in enumerate(runs):
            mine = [c for c in crops if c.run == ri]
            by_frame: dict[int, list[Crop]] = {}
            for c in mine:
                by_frame.setdefault(c.frame, []).append(c)
            for f, rgb in _frames_of(run, list(by_frame)):
                for c in by_frame[f]:
                    _write_crop(tmp, run, rgb, c, cfg, coco)
                    bar.advance()
    return coco


def _write_crop(tmp: Path, run, rgb: np.ndarray, c: Crop, cfg: ExportConfig, coco: dict) -> None:
    img = F.image_path(tmp, c.split, c.stem)
    _write_image(img, rgb, c, cfg)
    insts = crop_instances(run.gt, c, cfg.scale)
    ow, oh = _out_side(c, cfg.scale)
    if cfg.format == "yolo-pose":
        F.label_path(tmp, c.split, c.stem).write_text(F.yolo_label_text(insts, ow, oh))
    rows, inst = coco[c.split]
    rows.append({"id": len(rows) + 1, "file_name": f"images/{c.split}/{c.stem}.jpg", "width": ow, "height": oh})
    inst.append(insts)


def _record(runs, crops: list[Crop], cfg: ExportConfig, has_val: bool) -> dict:
    counts = {s: {"images": sum(c.split == s for c in crops), "negatives": sum(c.split == s and not c.anns
                                                                                for c in crops),
                  "instances": sum(len(c.anns) for c in crops if c.split == s)} for s in ("train", "val")}
    return {"format": cfg.format, "options": asdict(cfg), "val": "images/val" if has_val else "same as train",
            "runs": [{"path": str(r.path), "seed": r.manifest.get("seed"), "scene": r.manifest.get("scene"),
                      "ground_truth_sha256": file_sha256(r.path / "ground_truth.json")} for r in runs],
            "counts": counts, "git_revision": git_revision(),
            "images": [{"file": f"images/{c.split}/{c.stem}.jpg", "run": c.run, "frame": c.frame,
                        "crop_xywh_px": list(c.xywh), "annotation_ids": [int(runs[c.run].gt.annotations[i]["id"])
                                                                         for i in c.anns]} for c in crops]}


def _check_out(out: Path) -> None:
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise file_error(out, "already exists and is not empty: choose another --out or remove it")


def _fresh_out(out: Path) -> Path:
    """The temporary folder an export is written to, beside ``out`` (renamed at the end)."""
    _check_out(out)
    tmp = out.parent / f".{out.name}.{os.getpid()}.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    for split in ("train", "val"):
        (tmp / "images" / split).mkdir(parents=True)
        (tmp / "labels" / split).mkdir(parents=True)
    return tmp


def export_runs(run_paths: list[str | Path], out: str | Path, cfg: ExportConfig | None = None) -> dict:
    """Export crops of the runs' frames to ``out`` (written whole or not at all). Returns
    the summary: ``out``, ``counts`` per split, ``data_yaml`` or ``coco`` paths."""
    cfg = cfg or ExportConfig()
    out = Path(out)
    _check_out(out)
    runs = [load_run(p) for p in run_paths]
    for r in runs:
        if r.gt is None:
            raise file_error(r.path / "ground_truth.json", "not found: export needs a placed run's ground truth")
    crops = plan_crops(runs, cfg)
    if not any(c.anns for c in crops):
        raise RangebenchError(f"{', '.join(str(r.path) for r in runs)}: no person fits the export options "
                              f"(--height-px {cfg.height_px[0]:g},{cfg.height_px[1]:g}, --series, --tile): nothing "
                              f"to export")
    tmp = _fresh_out(out)
    try:
        coco = _write_all(tmp, runs, crops, cfg)
        has_val = any(c.split == "val" for c in crops)
        if cfg.format == "yolo-pose":
            (tmp / F.DATA_YAML).write_text(F.data_yaml_text(out, has_val))
        else:
            shutil.rmtree(tmp / "labels")
            (tmp / "annotations").mkdir()
            for split, (rows, insts) in coco.items():
                if rows:
                    F.coco_path(tmp, split).write_text(to_json(F.coco_document(rows, insts), indent=None))
        rec = _record(runs, crops, cfg, has_val)
        write_json_atomic(tmp / F.RECORD, rec)
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    paths = {"data_yaml": str(out / F.DATA_YAML)} if cfg.format == "yolo-pose" else \
        {"coco": [str(F.coco_path(out, s)) for s in ("train", "val") if coco[s][0]]}
    return {"out": str(out), "format": cfg.format, "counts": rec["counts"], **paths}
