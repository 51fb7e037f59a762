"""``rangebench eval``: sweep (or reuse) detections, track, match, bin, write the outputs.

Outputs (``docs/run-folder.md``): ``detections.json``, ``tracks.json``, ``metrics.csv``,
``metrics.json``, ``figure.png``, ``run.rrd``, ``eval_manifest.json``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from rangebench import progress, runio
from rangebench.errors import RangebenchError
from rangebench.binning import parse_bins
from rangebench.evaluate.coco import oks_ap
from rangebench import runfolder as rf
from rangebench.evaluate.matching import IOU_MATCH
from rangebench.evaluate.metrics import FrameMatch, bin_table, match_frames, park_rows, resort_rows
from rangebench.runfolder import DETECTIONS, EVAL_MANIFEST, RunFolder, from_coco_results, load_run, read_json, \
    to_coco_results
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

    def __post_init__(self):
        if int(self.stride) < 1:
            raise RangebenchError(f"--stride: expected an integer >= 1, got {self.stride}")
        if self.protocol not in (None, "park", "resort"):
            raise RangebenchError(f"--protocol: expected park or resort, got {self.protocol!r}")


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


def detector_key(det_cfg, tile_cfg, stride: int, run: RunFolder) -> dict:
    """What the detections depend on; a cached ``detections.json`` is reused only when
    all of it is equal (the weights by content hash)."""
    from rangebench.detect.backend import resolve_model

    weights = resolve_model(det_cfg.model)
    sha = runio.file_sha256(weights) if weights.is_file() else "dir:" + hashlib.sha256(
        b"".join(p.read_bytes() for p in sorted(weights.glob("*")) if p.is_file())).hexdigest()
    return {"model": str(weights), "model_sha256": sha, "detector": asdict(det_cfg), "tiles": asdict(tile_cfg),
            "stride": int(stride), "n_frames": run.n_frames,
            "videos": [{"file": c.path.name, "size": c.path.stat().st_size} for c in run.clips]}


def store_detections(run_dir: Path, results: list[dict], key: dict, tracker: str) -> None:
    """Write ``detections.json`` and, at once, the cache key with the file's hash into
    ``eval_manifest.json``, so that a crash later in the eval can never pair these
    detections with another key (a later eval reuses them only on an equal key)."""
    sha = rf.write_detections(run_dir, results)
    rf.write_eval_manifest(run_dir, {"detections_cache": {"key": key, "sha256": sha}, "tracker": tracker,
                                     "complete": False})


def _cached_detections(run: RunFolder, key: dict, frames) -> dict[int, PoseDetections] | None:
    det_path, man_path = run.path / DETECTIONS, run.path / EVAL_MANIFEST
    if not det_path.exists() or not man_path.exists():
        return None
    try:
        man = read_json(man_path, "eval manifest")
        cache = man.get("detections_cache", {})
        if cache.get("key") != _plain(key) or cache.get("sha256") != runio.file_sha256(det_path):
            return None
        dets = rf.read_detections(det_path)
        for f in frames:
            dets.setdefault(int(f), PoseDetections.empty())
        return dets
    except (RangebenchError, KeyError, TypeError, ValueError) as e:
        log.warning("ignoring the detections cache: %s", e)
        return None


def _sweep(run: RunFolder, det_cfg, tile_cfg, frames: list[int], show_progress: bool) -> dict[int, PoseDetections]:
    """Run the tiled sweep over the evaluated frames of every clip."""
    from rangebench.detect import load_detector, sweep_video

    detector = load_detector(det_cfg)
    out: dict[int, PoseDetections] = {}
    for clip in run.clips:
        local = [f - clip.frame_offset for f in frames if clip.frame_offset <= f < clip.frame_offset + clip.n_frames]
        if local:
            for i, dets in sweep_video(detector, clip.path, tile_cfg, frames=local, progress=show_progress):
                out[clip.frame_offset + int(i)] = dets
    for f in frames:
        out.setdefault(f, PoseDetections.empty())
    return out


# ----------------------------------------------------------------------------- tracking

def _track_park(run: RunFolder, dets_by_frame: dict[int, PoseDetections], stride: int) -> tuple[dict, str]:
    """ByteTrack over the evaluated frames of each clip (ids restart per clip)."""
    try:
        from rangebench.track import ByteTrackAdapter
    except ImportError:
        log.warning("rangebench.track is not available: detections stay untracked")
        return dets_by_frame, "none"
    out = dict(dets_by_frame)
    for clip in run.clips:
        tracker = ByteTrackAdapter(run.fps / stride)
        for f in sorted(f for f in dets_by_frame if clip.frame_offset <= f < clip.frame_offset + clip.n_frames):
            out[f] = tracker.update(dets_by_frame[f])
    return out, "bytetrack"


def _track_resort(run: RunFolder, dets_by_frame: dict[int, PoseDetections]) -> tuple[dict, dict[int, int | None]]:
    """The paper's central-person greedy tracker per clip. Returns detections with
    track id 1 on the central track (-1 elsewhere) and frame -> detection index."""
    try:
        from rangebench.track import central_track
    except ImportError:
        raise RangebenchError("the resort protocol needs rangebench.track (central-person tracker), which is not "
                              "available in this checkout") from None
    out, track = dict(dets_by_frame), {}
    size = (run.camera.width_px, run.camera.height_px)
    for clip in run.clips:
        fs = sorted(f for f in dets_by_frame if clip.frame_offset <= f < clip.frame_offset + clip.n_frames)
        idx = central_track([dets_by_frame[f] for f in fs], size)
        for f, j in zip(fs, idx):
            track[f] = None if j is None else int(j)
            d = dets_by_frame[f]
            tid = np.full(len(d), -1)
            if j is not None:
                tid[j] = 1
            out[f] = d.with_track_ids(tid)
    return out, track


def _resort_subjects(run: RunFolder) -> dict[int, tuple[int, str | None]]:
    """Sequence -> (character id, intent) of the clip's one subject: from the sequence's
    ground truth, else its clip in ``manifest.clips``, else the manifest's ``intent``."""
    clips = run.manifest.get("clips") or []
    out = {}
    for s, a, b in run.sequences:
        cid, intent = 0, run.manifest.get("intent")
        for k, c in enumerate(clips):
            off = int(c.get("frame_offset", 0))
            if off <= a < off + int(c.get("n_frames", 0)):
                cid, intent = int(c.get("character_id", k)), c.get("intent", intent)
        if run.gt is not None:
            ann = next((run.gt.annotations[i] for f in range(a, b) for i in run.gt.by_frame.get(f, [])), None)
            if ann is not None:
                cid, intent = int(ann.get("character_id", cid)), ann.get("intent", intent)
        out[s] = (cid, intent)
    return out


def foot_pixel(dets: PoseDetections, i: int) -> np.ndarray:
    """Foot point (2,) px of detection ``i`` (``PoseDetections.foot_px``)."""
    return dets.foot_px()[i]


def geometric_distances(run: RunFolder, dets_by_frame, track: dict[int, int | None]) -> dict[int, float]:
    """Slant range camera -> foot point of the tracked detection, by casting the foot
    pixel onto the ground plane with the run's camera model and pose."""
    from rangebench.camera import pixel_to_ground

    if run.poses is None:
        raise RangebenchError(f"{run.path / 'poses.npz'}: camera poses not found (needed for per-frame distances)")
    out = {}
    for f, j in track.items():
        if j is None:
            continue
        hit = pixel_to_ground(run.camera, run.poses[f], foot_pixel(dets_by_frame[f], j)[None])
        out[f] = float(hit.slant_range_m[0]) if hit.hit[0] else math.nan
    return out


# ----------------------------------------------------------------------------- intent

def _load_intent(opts: EvalOptions):
    """(classifier, sequence_intent, note); classifier None when unavailable."""
    if not opts.intent:
        return None, None, "intent disabled (--no-intent)"
    if opts.stride > 1:
        return None, None, f"intent needs every frame (60-frame windows); skipped at --stride {opts.stride}"
    try:
        from rangebench.intent import load_classifier, sequence_intent
    except ImportError:
        return None, None, "no intent model (rangebench.intent not available)"
    try:
        return load_classifier(opts.intent_model), sequence_intent, "ok"
    except RangebenchError:
        if opts.intent_model:
            raise
        return None, None, "no intent model (no shipped checkpoint)"


def _apply_intent(rows: list[dict], clf, seq_intent, series_frames: dict[tuple[int, int], tuple[list[int], list]],
                  dets_by_frame, show_progress: bool = False) -> None:
    """Fill ``intent_pred``/``c10`` of each row from its per-frame detections."""
    with progress.task("intent", len(rows), unit="characters", enabled=show_progress) as bar:
        for r in rows:
            bar.advance()
            _row_intent(r, clf, seq_intent, series_frames, dets_by_frame)


def _row_intent(r: dict, clf, seq_intent, series_frames, dets_by_frame) -> None:
    key = (r["sequence"], r["character_id"])
    if key in series_frames:
        fs, det_idx = series_frames[key]
        T = len(fs)
        xy, conf, present = np.zeros((T, 17, 2)), np.zeros((T, 17)), np.zeros(T, bool)
        for t, (f, j) in enumerate(zip(fs, det_idx)):
            if j is not None and j >= 0:
                d = dets_by_frame[f]
                xy[t], conf[t], present[t] = d.kpt_xy_px[j], d.kpt_conf[j], True
        res = seq_intent(clf, xy, conf, present)
        r["intent_pred"] = res.get("intent")
        r["c10"] = math.nan if res.get("c10") is None else float(res["c10"])
        r["n_intent_windows"] = int(res.get("n_windows", 0))


# ----------------------------------------------------------------------------- outputs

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
        keep = [a["id"] for a, d in zip(anns, dist) if lo <= d < hi and (series == "real" or a.get("source") == series)]
        return oks_ap(images, anns, res, keep, owners if matches else None)

    return ap_fn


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
        r, ci = v["drop_below_range_m"], v["drop_below_range_ci_m"]
        txt = "never below 0.5 in the populated bins" if r is None else f"{r:.1f} m"
        if r is not None and ci[0] is not None:
            txt += f" (95% CI {ci[0]:.1f}-{ci[1]:.1f} m)"
        lines.append(f"- {s}: detection rate drops below 0.5 at {txt}; {v['n_characters']} characters")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the pipeline

def run_eval(opts: EvalOptions) -> dict:
    """Evaluate one run folder; returns the result that ``--json`` prints."""
    from rangebench.detect import DetectorConfig, TileConfig

    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    scale = None  # per-unit timings of a sharded sweep, for the manifest
    det_cfg = opts.detector or DetectorConfig()
    tile_cfg = opts.tiles or TileConfig()
    edges = parse_bins(opts.bins)
    run = load_run(opts.run)
    protocol = opts.protocol or run.protocol
    stride = int(opts.stride)
    frames = list(range(0, run.n_frames, stride))
    timings["load_s"] = time.perf_counter() - t0

    # detections: reuse when the same model/backend/tiles/stride produced them
    t = time.perf_counter()
    key = detector_key(det_cfg, tile_cfg, stride, run)
    dets = _cached_detections(run, key, frames) if opts.reuse_detections else None
    cached = dets is not None
    if cached:
        progress.message(f"reusing {run.path / DETECTIONS} (same model, backend, tiles and stride)")
        tracker = read_json(run.path / EVAL_MANIFEST, "eval manifest").get("tracker", "cached")
    elif opts.workers is not None and opts.workers.parallel:
        from rangebench.evaluate.shard import sweep_sharded

        dets, scale = sweep_sharded(run, det_cfg, tile_cfg, frames, key, opts.workers, opts.progress)
        timings["sweep_s"] = time.perf_counter() - t
    else:
        dets = _sweep(run, det_cfg, tile_cfg, frames, opts.progress)
        timings["sweep_s"] = time.perf_counter() - t
    t = time.perf_counter()
    track = None
    if protocol == "resort":
        # pure numpy and deterministic: cheap to redo, so cached detections need no stored track
        dets, track = _track_resort(run, dets)
        tracker = "central-greedy"
    elif not cached:
        dets, tracker = _track_park(run, dets, stride)
    timings["track_s"] = time.perf_counter() - t
    t = time.perf_counter()
    results = detections_to_coco(dets)
    if not cached:
        store_detections(run.path, results, key, tracker)
        from rangebench.evaluate.shard import clear_units

        clear_units(run.path)
        # metrics from the stored (rounded) values, so a re-bin from the cache gives
        # exactly the numbers of this run
        dets = detections_from_coco(results, frames)
    timings["detections_io_s"] = time.perf_counter() - t

    # per-character rows
    t = time.perf_counter()
    clf, seq_intent, intent_note = _load_intent(opts)
    matches: dict[int, FrameMatch] = {}
    if protocol == "park":
        if run.gt is None:
            raise RangebenchError(f"{run.path / 'ground_truth.json'}: ground truth not found (park needs it)")
        matches = match_frames(run.gt, dets, frames, opts.iou_min)
        rows = park_rows(run.gt, dets, matches)
        per_char: dict[tuple[int, int], tuple[list[int], list]] = {}
        for f in frames:
            m = matches[f]
            for ai, d in zip(m.ann_idx, m.det_idx):
                a = run.gt.annotations[ai]
                k = (int(a.get("sequence", 0)), int(a.get("character_id", 0)))
                per_char.setdefault(k, ([], []))
                per_char[k][0].append(f)
                per_char[k][1].append(int(d))
        tracks_doc = {"tracker": tracker, "frames": {str(f): {str(int(tid)): i for i, tid in enumerate(dets[f].track_id)
                                                             if tid >= 0} for f in frames}}
    else:
        gt_dist = None
        if run.gt is not None:
            from rangebench.evaluate.matching import iou_matrix

            gt_dist = {}
            for f in frames:
                idx, xyxy, _, _ = run.gt.frame_arrays(f)
                if not idx:
                    continue
                k = 0  # one subject per clip; with several, the one under the tracked box
                if track.get(f) is not None and len(idx) > 1:
                    k = int(np.argmax(iou_matrix(dets[f].xyxy_px[[track[f]]], xyxy)[0]))
                gt_dist[f] = float(run.gt.annotations[idx[k]].get("distance_m", math.nan))
        dist = geometric_distances(run, dets, track)
        subjects = _resort_subjects(run)
        rows = resort_rows(track, dets, run.sequences, frames, dist, gt_dist, subjects=subjects)
        per_char = {}
        for s, a, b in run.sequences:
            fs = [f for f in frames if a <= f < b]
            per_char[(s, subjects[s][0])] = (fs, [track.get(f) if track.get(f) is not None else -1 for f in fs])
        tracks_doc = {"tracker": tracker, "central_track": {str(f): track.get(f) for f in frames},
                      "distance_m": {str(f): v for f, v in dist.items()}}
    if clf is not None:
        _apply_intent(rows, clf, seq_intent, per_char, dets, opts.progress)
    timings["metrics_s"] = time.perf_counter() - t

    t = time.perf_counter()
    rng = np.random.default_rng(opts.seed)
    table, summary = bin_table(rows, edges, rng, opts.n_boot, _ap_function(run, frames, results, matches))
    timings["bins_s"] = time.perf_counter() - t

    model_name = key["model"]
    result = {
        "run": str(run.path), "protocol": protocol, "stride": stride,
        "stride_note": stride_note(stride),
        "model": model_name, "backend": det_cfg.backend, "imgsz": det_cfg.imgsz,
        "tile_px": tile_cfg.tile_px, "overlap_px": tile_cfg.overlap_px, "full_frame": tile_cfg.full_frame,
        "iou_min": opts.iou_min, "bins_spec": opts.bins, "bin_edges_m": [float(e) for e in edges],
        "n_frames_evaluated": len(frames), "n_detections": len(results), "n_characters": len(rows),
        "detections_cached": cached, "tracker": tracker, "intent": intent_note,
        "bins": table, "summary": summary,
    }
    rf.write_tracks(run.path, tracks_doc)
    t = time.perf_counter()
    from rangebench.viz.figures import park_figure

    crossing = {s: v["drop_below_range_m"] for s, v in summary["series"].items()}
    park_figure(run.path / "figure.png", _plain(table),
                title=f"{run.path.name}: {protocol}, {Path(model_name).name} ({det_cfg.backend}), "
                      f"tiles {tile_cfg.tile_px}px @ {det_cfg.imgsz}",
                subtitle="" if stride == 1 else stride_note(stride),
                intent_note=None if clf is not None else intent_note, threshold_range=crossing)
    timings["figure_s"] = time.perf_counter() - t
    outputs = ["detections.json", "tracks.json", "metrics.csv", "metrics.json", "figure.png", "eval_manifest.json"]
    if opts.rerun:
        t = time.perf_counter()
        from rangebench.viz.eval_recording import write_eval_recording

        write_eval_recording(run.path / "run.rrd", run, frames, dets, matches, table, summary,
                             tile_cfg, _summary_text(_plain(result)), opts.progress, rows=rows)
        timings["rerun_s"] = time.perf_counter() - t
        outputs.insert(5, "run.rrd")
    timings["total_s"] = time.perf_counter() - t0
    result["outputs"] = outputs
    result["timings"] = {k: round(v, 3) for k, v in timings.items()}
    rf.write_metrics(run.path, result, rows, table)
    rf.write_eval_manifest(run.path, {
        "detections_cache": {"key": key, "sha256": runio.file_sha256(run.path / DETECTIONS)},
        "tracker": tracker, "complete": True,
        "options": {"bins": opts.bins, "stride": stride, "protocol": protocol, "iou_min": opts.iou_min,
                    "seed": opts.seed, "n_boot": opts.n_boot, "intent_model": opts.intent_model,
                    "intent": intent_note, "rerun": opts.rerun, "detector": asdict(det_cfg), "tiles": asdict(tile_cfg)},
        "detections_cached": cached, "timings": result["timings"], "sweep_scale_out": scale,
        "git_revision": runio.git_revision(),
        "versions": runio.versions(), "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    })
    return result


def _plain(obj):
    """JSON-plain copy (NaN -> None, numpy -> Python), as the outputs hold it."""
    return json.loads(runio.to_json(obj))

