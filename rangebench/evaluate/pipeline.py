"""``rangebench eval``: sweep (or reuse) detections, track, match, bin, write the outputs.

Outputs (``docs/run-folder.md``): ``detections.json``, ``tracks.json``, ``metrics.csv``,
``metrics.json``, ``figure.png``, ``run.rrd``, ``eval_manifest.json``.
"""

from __future__ import annotations

import logging
import math
import shutil
import time
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np

from rangebench import progress, runio
from rangebench import runfolder as rf
from rangebench.binning import parse_bins
from rangebench.detect.run_sweep import (  # noqa: F401  (detector_key, store_detections: re-exported)
    detector_key,
    plain,
    run_detections,
    store_detections,
)
from rangebench.errors import RangebenchError, field_error, file_error
from rangebench.evaluate.coco import oks_ap
from rangebench.evaluate.matching import IOU_MATCH
from rangebench.evaluate.metrics import (
    FrameMatch,
    annotation_series,
    bin_table,
    elevation_split,
    match_frames,
    range_text,
)
from rangebench.evaluate.tile_fit import swept_tiles, with_fits_in_tile
from rangebench.intent.annotate import annotate
from rangebench.protocols.base import Protocol, Scored, Tracked  # noqa: F401  (the contract's types, re-exported)
from rangebench.protocols.catalog import names as protocol_names
from rangebench.runfolder import (
    DETECTIONS,
    EVAL_MANIFEST,
    RunFolder,
    from_coco_results,
    load_run,
    read_json,
    to_coco_results,
)
from rangebench.runfolder.commit import commit, new_staging
from rangebench.types import PoseDetections

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalOptions:
    """Everything ``rangebench eval`` can be told. ``detector`` / ``tiles`` are the
    detect module's ``DetectorConfig`` / ``TileConfig`` (None: their defaults)."""

    run: Path
    bins: str = "10m"
    detector: object = None
    tiles: object = None
    tiling: object = None  # None: the uniform grid; a detect.adaptive.AdaptiveConfig: adaptive layouts
    stride: int = 1
    protocol: str | None = None  # None: the run's manifest says
    intent_model: str | None = None
    intent: bool = True
    rerun: bool = True
    iou_min: float = IOU_MATCH
    seed: int = 0
    n_boot: int = 1000
    reuse_detections: bool = True
    progress: bool = True
    workers: object = None  # rangebench.schedule.Workers: sweep frame ranges in parallel (None: serially)
    # a COCO results file (an earlier eval's detections.json of this run, e.g. a frozen
    # golden one) evaluated instead of a sweep: no detector runs; metrics.json and
    # eval_manifest.json name it and its sha256 under detections_source
    detections_file: Path | None = None

    def __post_init__(self):
        if int(self.stride) < 1:
            raise field_error("stride", f"expected an integer >= 1, got {self.stride}")
        if self.detections_file is not None and not Path(self.detections_file).is_file():
            raise file_error(self.detections_file, "detections file not found")
        if self.protocol is not None and self.protocol not in protocol_names():
            raise RangebenchError(f"protocol: expected one of {', '.join(protocol_names())}, got {self.protocol!r}")


# ----------------------------------------------------------------------------- detections I/O

def detections_to_coco(dets_by_frame: dict[int, PoseDetections]) -> list[dict]:
    """COCO results list of all frames (the detect module's row format), ordered by frame."""
    return [row for f in sorted(dets_by_frame) for row in to_coco_results(f, dets_by_frame[f])]


def detections_from_coco(results: list[dict], frames) -> dict[int, PoseDetections]:
    """Inverse of ``detections_to_coco``; every frame in ``frames`` gets an entry."""
    out = from_coco_results(results)
    for f in frames:
        out.setdefault(int(f), PoseDetections.empty())
    return out


# ----------------------------------------------------------------------------- outputs

def unmatched_summary(run: RunFolder, dets: dict[int, PoseDetections], matches: dict[int, FrameMatch],
                      frames: list[int], edges: np.ndarray, opts: EvalOptions) -> dict | None:
    """Unmatched detections per frame and precision per bin and overall
    (``evaluate.unmatched``); None without ground truth. Its own seeded generator, so
    the other intervals do not change with it."""
    from rangebench.evaluate.unmatched import ground_range_fn, matched_detections, unmatched_table

    if run.gt is None:
        return None
    if not matches:  # resort: matching is only needed here
        matches = match_frames(run.gt, dets, frames, opts.iou_min)
    rng = np.random.default_rng([int(opts.seed), 11])
    return unmatched_table(dets, matched_detections(matches), frames, edges, ground_range_fn(run.camera, run.poses),
                           rng, opts.n_boot, opts.iou_min)


def add_unmatched_columns(table: list[dict], unmatched: dict | None) -> None:
    """Copy each bin's unmatched detections per frame and precision (all series together:
    an unmatched detection has no series) onto that bin's rows as ``bin_*`` columns."""
    by_bin = {b["bin"]: b for b in (unmatched or {}).get("bins", [])}
    for e in table:
        b = by_bin.get(e["bin"], {})
        e["bin_unmatched_per_frame"] = b.get("unmatched_per_frame", math.nan)
        e["bin_precision"] = b.get("precision", math.nan)


def _ap_function(run: RunFolder, frames: list[int], results: list[dict], matches: dict[int, FrameMatch]):
    """``ap_fn(lo, hi, series)`` for ``bin_table``: OKS AP of the evaluated frames'
    annotations whose own distance is in the bin (and source is the series).
    Detections matched (IoU) to a person outside the bin are left out of that bin's AP."""
    if run.gt is None:
        return None
    fset = set(frames)
    anns = [a for a in run.gt.annotations if int(a["image_id"]) in fset]
    images = [im for im in run.gt.images if int(im["id"]) in fset]
    dist = np.array([float(a.get("distance_m", math.nan)) for a in anns])
    res = [r for r in results if int(r["image_id"]) in fset]
    owner_of: dict[tuple[int, int], int] = {}
    for f, m in matches.items():
        for ai, j in zip(m.ann_idx, m.det_idx):
            if j >= 0:
                owner_of[(f, int(j))] = int(run.gt.annotations[ai]["id"])
    # results are in frame order, detections in index order within a frame
    owners, seen = [], {}
    for r in res:
        f = int(r["image_id"])
        j = seen.get(f, 0)
        seen[f] = j + 1
        owners.append(owner_of.get((f, j)))

    def ap_fn(lo, hi, series):
        keep = [a["id"] for a, d in zip(anns, dist)
                if lo <= d < hi and (series == "real" or annotation_series(a) == series)]
        return oks_ap(images, anns, res, keep, owners if matches else None)

    return ap_fn


def precision_note(det_cfg) -> str:
    """What ``--precision`` ran: OpenVINO's choice, strict f32, or the INT8 recipe."""
    if det_cfg.precision == "int8":
        from rangebench.detect.int8 import CALIB_FRAMES, CALIB_SAMPLES

        return (f"int8 (NNCF post-training quantisation on {CALIB_SAMPLES} tiles/full-frame inputs "
                f"from {CALIB_FRAMES} frames of this run's video)")
    if det_cfg.backend != "openvino":
        return "f32"
    if det_cfg.precision == "f32":
        return "f32"
    return "auto (OpenVINO's choice: bf16 on CPUs with AMX/AVX512-BF16, else f32)"


def stride_note(stride: int) -> str:
    """``"every frame evaluated"``, ``"every 2nd frame evaluated"``, ``"every 11th ..."``."""
    if stride == 1:
        return "every frame evaluated"
    suffix = "th" if 10 <= stride % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(stride % 10, "th")
    return f"every {stride}{suffix} frame evaluated"


def _summary_text(result: dict) -> str:
    lines = [f"# rangebench eval: {Path(result['run']).name}", "",
             f"protocol **{result['protocol']}**, model `{Path(result['model']).name}` ({result['backend']}), "
             f"tiles {result['tile_px']}/{result['overlap_px']} px at imgsz {result['imgsz']}, "
             f"stride {result['stride']} ({result['stride_note']})", ""]
    for s, v in result["summary"]["series"].items():
        lines.append(f"- {s}: {range_text(v, 'd50', short=True)}; {range_text(v, 'd90', short=True)}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the pipeline

def run_eval(opts: EvalOptions, protocol: Protocol | Callable[[str], Protocol]) -> dict:
    """Evaluate one run folder; returns the result that ``--json`` prints.

    ``protocol``: the protocol, or the lookup by name (``rangebench.protocols.get``, which
    the caller hands in: eval does not import the registry, which sits above the stages
    with the plugins) of ``opts.protocol``, else of the one the run's manifest names.

    Cached-or-swept detections -> the protocol's tracker -> its per-character rows ->
    intent -> distance bins -> outputs. The run folder's lock (``runfolder.lock``) is held
    throughout: a second writer is one line naming this one."""
    from rangebench.runfolder.lock import run_lock

    with run_lock(opts.run, "eval"):
        return _run_eval(opts, protocol)


def _run_eval(opts: EvalOptions, lookup: Protocol | Callable[[str], Protocol]) -> dict:
    from rangebench.detect import DetectorConfig, TileConfig

    clock = _Clock()
    det_cfg, tile_cfg = opts.detector or DetectorConfig(), opts.tiles or TileConfig()
    edges = parse_bins(opts.bins)
    run = load_run(opts.run)
    rf.check_videos(run, for_rerun=opts.rerun)  # before any sweeping: the video holds every frame and decodes
    protocol = lookup if isinstance(lookup, Protocol) else lookup(opts.protocol or _manifest_protocol(run))
    protocol.check_run(run)
    frames = list(range(0, run.n_frames, int(opts.stride)))
    clock.lap("load_s")
    key, dets, source, scale, tiler = run_detections(
        run, det_cfg, tile_cfg, frames, stride=int(opts.stride), tiling=opts.tiling,
        detections_file=opts.detections_file, reuse=opts.reuse_detections, workers=opts.workers,
        show_progress=opts.progress)
    if source["kind"] == "sweep":
        clock.lap("sweep_s")
    cached = source["kind"] != "sweep"
    tracked = protocol.track(run, dets, int(opts.stride), cached)
    clock.lap("track_s")
    out = new_staging(run.path)  # every output is written here first, then committed together
    results, tracked.dets, tracker = _store(run, out, tracked, key, frames, source)
    clock.lap("detections_io_s")
    scored = protocol.rows(run, tracked, frames, opts.iou_min)
    scored.rows = with_fits_in_tile(scored.rows, run.gt, scored.matches,
                                    swept_tiles(run.camera.width_px, run.camera.height_px, tile_cfg, tiler))
    scored.tracks_doc = {"tracker": tracker, **scored.tracks_doc}
    intent_note, intent_classifier = _intent(opts, scored, tracked.dets)
    clock.lap("metrics_s")
    table, summary = bin_table(scored.rows, edges, np.random.default_rng(opts.seed), opts.n_boot,
                               _ap_function(run, frames, results, scored.matches))
    by_elevation = elevation_split(scored.rows, edges, np.random.default_rng([opts.seed, 1]), opts.n_boot)
    unmatched = unmatched_summary(run, tracked.dets, scored.matches, frames, edges, opts)
    add_unmatched_columns(table, unmatched)
    clock.lap("bins_s")
    result = _result(run, protocol.name, opts, det_cfg, tile_cfg, key, frames, results, scored, cached, tracker,
                     intent_note, edges, table, summary)
    result["detections_source"] = source
    if source["kind"] == "file":
        result.update(_file_provenance(source))
    result["by_view_elevation"] = by_elevation
    result["intent_classifier"] = intent_classifier
    result["tiling"] = {"mode": "given detections"} if source["kind"] == "file" else _tiling_summary(tiler, frames)
    result["unmatched"] = unmatched
    _write_outputs(run, out, opts, result, scored, tracked.dets, frames, table, summary, det_cfg, tile_cfg, clock,
                   tiler)
    _write_manifest(out, opts, key, tracker, intent_note, cached, det_cfg, tile_cfg, result, scale)
    commit(run.path, out, EVAL_MANIFEST)
    from rangebench.detect.run_sweep import clear_units

    clear_units(run.path)  # the sweep's unit files, kept until the committed detections.json holds them
    return result


def _manifest_protocol(run: RunFolder) -> str:
    """The run's protocol, one line naming manifest.json when no plugin has that name."""
    known = protocol_names()
    if run.protocol not in known:
        raise file_error(run.path / rf.MANIFEST,
                         f"protocol: expected one of {', '.join(map(repr, known))}, got {run.protocol!r}")
    return run.protocol


def _file_provenance(source: dict) -> dict:
    """What metrics.json says ran when no detector ran: the detections' file."""
    name = Path(source["file"]).name
    return {"model": f"{name} (given detections)", "backend": "given", "precision": "given",
            "precision_note": f"no detector ran: detections read from {name} (sha256 {source['sha256'][:16]})"}


class _Clock:
    """Stage timings (seconds) for ``metrics.json``."""

    def __init__(self):
        self.t0 = self.t = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = now - self.t
        self.t = now

    def rounded(self) -> dict[str, float]:
        return {k: round(v, 3) for k, v in {**self.laps, "total_s": time.perf_counter() - self.t0}.items()}


def _store(run: RunFolder, out: Path, tracked: Tracked, key: dict, frames: list[int], source: dict):
    """COCO rows of the tracked detections; fresh ones (and given ones, whose track ids
    a protocol may have redone) are stored and read back, so that metrics come from the
    stored (rounded) values and a re-bin from the cache gives exactly the numbers of this
    run. Returns (rows, detections, tracker)."""
    tracker = tracked.tracker
    if source["kind"] == "cache" and tracker is None:
        tracker = read_json(run.path / EVAL_MANIFEST, "eval manifest").get("tracker", "cached")
    results = detections_to_coco(tracked.dets)
    if source["kind"] == "cache":
        progress.message(f"reusing {run.path / DETECTIONS} (same model, backend, tiles and stride)")
        shutil.copyfile(run.path / DETECTIONS, out / DETECTIONS)
        return results, tracked.dets, tracker
    if source["kind"] == "file":
        progress.message(f"evaluating the detections of {source['file']} (no detector runs)")
        tracker = tracker or "from the detections file"
    store_detections(out, results, key, tracker)
    return results, detections_from_coco(results, frames), tracker


def _intent(opts: EvalOptions, scored: Scored, dets_by_frame) -> tuple[str, dict | None]:
    """Fill the rows' intent predictions when a classifier is available
    (``intent.annotate``); returns the note and what the outputs say about the classifier."""
    return annotate(scored.rows, scored.per_char, dets_by_frame, enabled=opts.intent, model=opts.intent_model,
                    stride=int(opts.stride), show_progress=opts.progress)


def _intent_caption(result: dict) -> str | None:
    """The figure's line over the intent panel: the classifier, then how many characters
    its abstain rule answered and the accuracy on those (``metrics.intent_coverage_line``)."""
    from rangebench.evaluate.metrics import intent_coverage_line

    ic = result.get("intent_classifier")
    if not ic:
        return None
    cover = intent_coverage_line(result["summary"]["series"], ic.get("abstain"))
    return ic["caption"] if cover is None else f"{ic['caption']}; {cover}"


def _static_footnote(rows: list[dict]) -> str | None:
    """Why a series has no intent: ``"real cutouts are static photos ..."``, None if none is static."""
    static = {r["source"] for r in rows if r.get("static")}
    if not static:
        return None
    return f"{' and '.join(sorted(static))}s are static photos (no motion): not scored for intent"


def _result(run, protocol: str, opts, det_cfg, tile_cfg, key, frames, results, scored: Scored, cached, tracker,
            intent_note, edges, table, summary) -> dict:
    stride = int(opts.stride)
    return {
        "run": str(run.path), "protocol": protocol, "stride": stride,
        "stride_note": stride_note(stride),
        "model": key.get("model"), "backend": det_cfg.backend, "imgsz": det_cfg.imgsz,
        "precision": det_cfg.precision, "precision_note": precision_note(det_cfg),
        "tile_px": tile_cfg.tile_px, "overlap_px": tile_cfg.overlap_px, "full_frame": tile_cfg.full_frame,
        "iou_min": opts.iou_min, "bins_spec": opts.bins, "bin_edges_m": [float(e) for e in edges],
        "n_frames_evaluated": len(frames), "n_detections": len(results), "n_characters": len(scored.rows),
        "detections_cached": cached, "tracker": tracker, "intent": intent_note,
        "bins": table, "summary": summary,
    }


def _write_outputs(run, out: Path, opts, result, scored: Scored, dets, frames, table, summary, det_cfg, tile_cfg,
                   clock: _Clock, tiler=None) -> None:
    """tracks.json, figure.png, run.rrd, then metrics.csv/json with the timings and
    outputs, into ``out`` (the staging folder)."""
    from rangebench.viz.figures import park_figure

    rf.write_tracks(out, scored.tracks_doc)
    stride = int(opts.stride)
    park_figure(out / "figure.png", _plain(table),
                title=f"{run.path.name}: {result['protocol']}, {Path(result['model']).name} ({result['backend']}"
                      f"{'' if result['precision'] == 'auto' else ', ' + result['precision']}), "
                      + (f"tiles {tile_cfg.tile_px}px @ {det_cfg.imgsz}" if tiler is None else
                         f"adaptive tiles ({tiler.cfg.goal} goal) @ {det_cfg.imgsz}"),
                subtitle="" if stride == 1 else stride_note(stride),
                intent_note=None if result["intent"] == "ok" else result["intent"], fits=_plain(summary["series"]),
                intent_footnote=_static_footnote(scored.rows), unmatched=_plain(result["unmatched"]),
                intent_caption=_intent_caption(result))
    clock.lap("figure_s")
    outputs = ["detections.json", "tracks.json", "metrics.csv", "metrics.json", "figure.png", "eval_manifest.json"]
    if opts.rerun:
        from rangebench.viz.eval_recording import write_eval_recording

        write_eval_recording(out / "run.rrd", run, frames, dets, scored.matches, table, summary,
                             tile_cfg, _summary_text(_plain(result)), opts.progress, rows=scored.rows,
                             layout_of=None if tiler is None else tiler.layout)
        clock.lap("rerun_s")
        outputs.insert(5, "run.rrd")
    result["outputs"] = outputs
    result["timings"] = clock.rounded()
    rf.write_metrics(out, result, scored.rows, table)


def _write_manifest(out: Path, opts, key, tracker, intent_note, cached, det_cfg, tile_cfg, result, scale) -> None:
    rf.write_eval_manifest(out, {
        "detections_cache": {"key": key, "sha256": runio.file_sha256(out / DETECTIONS)},
        "tracker": tracker, "complete": True,
        "options": {"bins": opts.bins, "stride": int(opts.stride), "protocol": result["protocol"],
                    "iou_min": opts.iou_min, "seed": opts.seed, "n_boot": opts.n_boot,
                    "intent_model": opts.intent_model, "intent": intent_note, "rerun": opts.rerun,
                    "detector": asdict(det_cfg), "tiles": asdict(tile_cfg),
                    "tiling": result.get("tiling", {"mode": "uniform"})},
        "detections_cached": cached, "detections_source": result["detections_source"],
        "timings": result["timings"], "sweep_scale_out": scale,
        "git_revision": runio.git_revision(),
        "versions": runio.versions(), "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    })


def _tiling_summary(tiler, frames: list[int]) -> dict:
    """``{"mode": "uniform"}``, or the adaptive tiler's summary (goal, band, layouts of
    the evaluated frames: tiles per frame, fallbacks, the first frame's bands and
    skipped rows). Every evaluated frame is counted: the layouts this process did not
    compute (cached detections, units swept before a resume or by other workers) are
    recomputed (deterministic; the tiler computes each frame once)."""
    if tiler is None:
        return {"mode": "uniform"}
    for f in frames:
        tiler.layout(f)
    return dict(tiler.summary(), mode="adaptive")


_plain = plain  # JSON-plain copy (NaN -> None, numpy -> Python), as the outputs hold it

