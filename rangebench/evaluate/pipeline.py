"""``rangebench eval``: sweep (or reuse) detections, track, match, bin, write the outputs.

The stages, each a value passed forward: ``Detections`` (``detect.run_sweep``) ->
``Tracked`` (the protocol's tracker) -> ``Scored`` (its per-character rows, with
``fits_in_tile`` and the intent stage's predictions) -> ``Report`` (``evaluate.report``)
-> the writers. Outputs (``docs/run-folder.md``): ``detections.json``, ``tracks.json``,
``metrics.csv``, ``metrics.json``, ``figure.png``, ``run.rrd``, ``eval_manifest.json``.
"""

from __future__ import annotations

import logging
import shutil
import time
from dataclasses import asdict, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

from rangebench import progress, runio
from rangebench import runfolder as rf
from rangebench.binning import parse_bins
from rangebench.detect.run_sweep import (  # noqa: F401  (detector_key, store_detections: re-exported)
    Detections,
    clear_units,
    detector_key,
    plain,
    run_detections,
    store_detections,
)
from rangebench.errors import file_error
from rangebench.evaluate.options import EvalOptions
from rangebench.evaluate.report import Report, build_report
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


# ----------------------------------------------------------------------------- the pipeline

def run_eval(opts: EvalOptions, protocol: Protocol | Callable[[str], Protocol]) -> dict:
    """Evaluate one run folder; returns the result that ``--json`` prints.

    ``protocol``: the protocol, or the lookup by name (``rangebench.protocols.get``, which
    the caller hands in: eval does not import the registry, which sits above the stages
    with the plugins) of ``opts.protocol``, else of the one the run's manifest names.

    ``Detections`` (cached, given or swept) -> ``Tracked`` -> ``Scored`` (with intent)
    -> ``Report`` -> the writers. The run folder's lock (``runfolder.lock``) is held
    throughout: a second writer is one line naming this one."""
    from rangebench.runfolder.lock import run_lock

    with run_lock(opts.run, "eval"):
        return _run_eval(opts, protocol)


def _run_eval(opts: EvalOptions, lookup: Protocol | Callable[[str], Protocol]) -> dict:
    clock = _Clock()
    parse_bins(opts.bins)  # a bad --bins is one line before anything loads
    run, protocol = _open(opts, lookup)
    frames = opts.frames(run.n_frames)
    clock.lap("load_s")
    detections = run_detections(run, opts.detector_config, opts.tile_config, frames, stride=int(opts.stride),
                                tiling=opts.tiling, detections_file=opts.detections_file,
                                reuse=opts.reuse_detections, workers=opts.workers, show_progress=opts.progress)
    if detections.kind == "sweep":
        clock.lap("sweep_s")
    tracked = protocol.track(run, detections.by_frame, int(opts.stride), detections.cached)
    clock.lap("track_s")
    out = new_staging(run.path)  # every output is written here first, then committed together
    results, tracked = _store(run, out, tracked, detections, frames)
    clock.lap("detections_io_s")
    scored = _score(run, protocol, tracked, frames, opts, detections)
    intent = annotate(scored.rows, scored.per_char, tracked.dets, enabled=opts.intent, model=opts.intent_model,
                      stride=int(opts.stride), show_progress=opts.progress)
    clock.lap("metrics_s")
    report = build_report(run, protocol.name, opts, detections, tracked, results, scored, intent)
    clock.lap("bins_s")
    doc = _write_outputs(run, out, opts, report, scored.tracks_doc, clock)
    _write_manifest(out, opts, detections, doc)
    commit(run.path, out, EVAL_MANIFEST)
    clear_units(run.path)  # the sweep's unit files, kept until the committed detections.json holds them
    return doc


def _open(opts: EvalOptions, lookup: Protocol | Callable[[str], Protocol]) -> tuple[RunFolder, Protocol]:
    """The run folder (its videos checked before any sweeping: they hold every frame and
    decode) and the protocol that evaluates it."""
    run = load_run(opts.run)
    rf.check_videos(run, for_rerun=opts.rerun)
    protocol = lookup if isinstance(lookup, Protocol) else lookup(opts.protocol or _manifest_protocol(run))
    protocol.check_run(run)
    return run, protocol


def _manifest_protocol(run: RunFolder) -> str:
    """The run's protocol, one line naming manifest.json when no plugin has that name."""
    known = protocol_names()
    if run.protocol not in known:
        raise file_error(run.path / rf.MANIFEST,
                         f"protocol: expected one of {', '.join(map(repr, known))}, got {run.protocol!r}")
    return run.protocol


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


def _store(run: RunFolder, out: Path, tracked: Tracked, detections: Detections,
           frames: list[int]) -> tuple[list[dict], Tracked]:
    """COCO rows of the tracked detections, and the ``Tracked`` the rest of eval reads:
    fresh detections (and given ones, whose track ids a protocol may have redone) are
    stored and read back, so that metrics come from the stored (rounded) values and a
    re-bin from the cache gives exactly the numbers of this run; its ``tracker`` is the
    one the stored detections name."""
    tracker, kind = tracked.tracker, detections.kind
    if kind == "cache" and tracker is None:
        tracker = read_json(run.path / EVAL_MANIFEST, "eval manifest").get("tracker", "cached")
    results = detections_to_coco(tracked.dets)
    if kind == "cache":
        progress.message(f"reusing {run.path / DETECTIONS} (same model, backend, tiles and stride)")
        shutil.copyfile(run.path / DETECTIONS, out / DETECTIONS)
        return results, replace(tracked, tracker=tracker)
    if kind == "file":
        progress.message(f"evaluating the detections of {detections.source['file']} (no detector runs)")
        tracker = tracker or "from the detections file"
    store_detections(out, results, detections.key, tracker)
    return results, replace(tracked, dets=detections_from_coco(results, frames), tracker=tracker)


def _score(run: RunFolder, protocol: Protocol, tracked: Tracked, frames: list[int], opts: EvalOptions,
           detections: Detections) -> Scored:
    """The protocol's rows, with the fraction of frames each character's box fits in a
    tile of the layout actually swept, and ``tracks.json`` naming the tracker."""
    scored = protocol.rows(run, tracked, frames, opts.iou_min)
    tiles_of = swept_tiles(run.camera.width_px, run.camera.height_px, opts.tile_config, detections.tiler)
    return replace(scored, rows=with_fits_in_tile(scored.rows, run.gt, scored.matches, tiles_of),
                   tracks_doc={"tracker": tracked.tracker, **scored.tracks_doc})


def _write_outputs(run: RunFolder, out: Path, opts: EvalOptions, report: Report, tracks_doc: dict,
                   clock: _Clock) -> dict:
    """tracks.json, figure.png, run.rrd, then metrics.csv/json with the timings and
    outputs, into ``out`` (the staging folder); returns the metrics document."""
    from rangebench.viz.figures import park_figure

    rf.write_tracks(out, tracks_doc)
    doc = report.doc
    park_figure(out / "figure.png", plain(report.table), title=report.title, subtitle=report.subtitle,
                intent_note=None if doc["intent"] == "ok" else doc["intent"], fits=plain(report.summary["series"]),
                intent_footnote=report.intent_footnote, unmatched=plain(doc["unmatched"]),
                intent_caption=report.intent_caption)
    clock.lap("figure_s")
    outputs = ["detections.json", "tracks.json", "metrics.csv", "metrics.json", "figure.png", "eval_manifest.json"]
    if opts.rerun:
        from rangebench.viz.eval_recording import write_eval_recording

        write_eval_recording(out / "run.rrd", run, report.frames, report.dets, report.matches, report.table,
                             report.summary, opts.tile_config, report.summary_text, opts.progress, rows=report.rows,
                             layout_of=None if report.tiler is None else report.tiler.layout)
        clock.lap("rerun_s")
        outputs.insert(5, "run.rrd")
    metrics = report.metrics_doc(outputs, clock.rounded())
    rf.write_metrics(out, metrics, report.rows, report.table)
    return metrics


def _write_manifest(out: Path, opts: EvalOptions, detections: Detections, doc: dict) -> None:
    """``eval_manifest.json``: the cache key with the stored detections' hash, the options
    and what ran (``doc``: the metrics document)."""
    rf.write_eval_manifest(out, {
        "detections_cache": {"key": detections.key, "sha256": runio.file_sha256(out / DETECTIONS)},
        "tracker": doc["tracker"], "complete": True,
        "options": {"bins": opts.bins, "stride": int(opts.stride), "protocol": doc["protocol"],
                    "iou_min": opts.iou_min, "seed": opts.seed, "n_boot": opts.n_boot,
                    "intent_model": opts.intent_model, "intent": doc["intent"], "rerun": opts.rerun,
                    "detector": asdict(opts.detector_config), "tiles": asdict(opts.tile_config),
                    "tiling": doc["tiling"]},
        "detections_cached": detections.cached, "detections_source": doc["detections_source"],
        "timings": doc["timings"], "sweep_scale_out": detections.scale,
        "git_revision": runio.git_revision(),
        "versions": runio.versions(), "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    })
