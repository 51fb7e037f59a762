"""The detections ``eval`` evaluates: from a given COCO results file, from the run's
cache (``detections.json`` with its key in ``eval_manifest.json``, reused on an equal
key), or from a sweep of the run's clips, INT8-quantised once when asked
(``run_detections``).

The sweep runs as units of work (``rangebench.schedule``): frame ranges of each clip,
each swept by a worker with its own detector into ``<run>/.sweep/<key>/``; the
detections are merged here in frame order, so tracking, matching and every output are
those of a serial sweep.

A unit's file is written atomically and kept until ``detections.json`` is stored: an
eval that was killed resumes with the ranges it had finished. The detector's outputs
on a frame do not depend on which worker ran it (checked for OpenVINO at 1 and 2
threads), so the number of workers never changes the detections."""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from rangebench import progress, runio
from rangebench import runfolder as rf
from rangebench.errors import RangebenchError, file_error
from rangebench.runfolder import DETECTIONS, EVAL_MANIFEST, read_json
from rangebench.types import PoseDetections

log = logging.getLogger(__name__)

SWEEP_UNIT_FRAMES = 20  # evaluated frames per unit (~1 min of a 4K tiled sweep on one core)
SWEEP_DIR = ".sweep"


def save_detections(path: Path, dets_by_frame: dict[int, PoseDetections]) -> None:
    """Exact arrays of the detections of some frames in one ``.npz`` (no pickles), atomically."""
    frames = sorted(dets_by_frame)
    ds = [dets_by_frame[f] for f in frames]
    cat = (lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape))
    with runio.atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, frames=np.array(frames, np.int64), counts=np.array([len(d) for d in ds], np.int64),
                     xyxy_px=cat([d.xyxy_px for d in ds], (0, 4)), score=cat([d.score for d in ds], (0,)),
                     kpt_xy_px=cat([d.kpt_xy_px for d in ds], (0, 17, 2)),
                     kpt_conf=cat([d.kpt_conf for d in ds], (0, 17)),
                     track_id=cat([d.track_id for d in ds], (0,)).astype(np.int64),
                     source=np.array([s for d in ds for s in d.source], dtype=str))


def load_detections(path: Path) -> dict[int, PoseDetections]:
    """Inverse of ``save_detections``."""
    with np.load(path, allow_pickle=False) as z:
        frames, counts = z["frames"], z["counts"]
        cols = {k: z[k] for k in ("xyxy_px", "score", "kpt_xy_px", "kpt_conf", "track_id")}
        source = [str(s) for s in z["source"]]
    out, a = {}, 0
    for f, n in zip(frames.tolist(), counts.tolist()):
        sl = slice(a, a + n)
        out[int(f)] = PoseDetections(cols["xyxy_px"][sl], cols["score"][sl], cols["kpt_xy_px"][sl],
                                     cols["kpt_conf"][sl], cols["track_id"][sl], tuple(source[sl]))
        a += n
    return out


_detector: dict = {}


def cached_detector(det_cfg, exported: str | None = None):
    """The detector of ``det_cfg`` in this process, loaded once (a serial sweep loads it
    here before its first unit, so a bad model file is one clear line up front).
    ``exported``: the INT8 model of ``precision="int8"`` (``detect.int8.int8_model``);
    later calls without it reuse the loaded one."""
    from rangebench.detect import load_detector

    key = repr(det_cfg)
    if _detector.get("key") != key or (exported is not None and _detector.get("exported") != exported):
        _detector.clear()
        _detector.update(key=key, exported=exported,
                         detector=load_detector(det_cfg, exported=Path(exported) if exported else None))
    return _detector["detector"]


_tilers: dict = {}


def run_layouts(run_path: str, det_cfg, tile_cfg, tiling, frame_offset: int):
    """``layouts(local_frame)`` of the adaptive tiling ``tiling`` (an
    ``AdaptiveConfig``) for one clip of the run at ``run_path``. The tiler (camera,
    poses, reliable band) is built once per process; a layout is a pure function of the
    frame's pose, so every worker lays a frame out alike. A frame without a pose falls
    back to the uniform grid silently here: the eval process warns about it."""
    k = (run_path, repr(det_cfg), repr(tile_cfg), repr(tiling))
    if k not in _tilers:
        from rangebench.detect.adaptive import tiler_for
        from rangebench.detect.backend import resolve_model
        from rangebench.runfolder import load_run

        run = load_run(run_path)
        _tilers.clear()
        _tilers[k] = tiler_for(resolve_model(det_cfg.model), det_cfg.imgsz, run.camera, run.poses, tiling, tile_cfg,
                               warn=lambda _msg: None)
    tiler = _tilers[k]
    return lambda i: tiler.layout(frame_offset + int(i))


def sweep_frame_range(det_cfg, tile_cfg, clip_path: str, local_frames: list[int], frame_offset: int,
                      exported: str | None, layout_src: tuple | None, out_path: str) -> dict:
    """Worker side: sweep ``local_frames`` of one clip (its own decode, its own detector,
    the worker's thread count) and store their detections under global frame indices.
    ``exported``: the INT8 model that ``sweep_sharded`` quantised for ``precision="int8"``;
    ``layout_src``: ``(run_path, AdaptiveConfig)`` for adaptive tiling (``run_layouts``)."""
    from rangebench.detect import sweep_video
    from rangebench.schedule import worker_threads

    if det_cfg.threads is None and worker_threads():
        det_cfg = replace(det_cfg, threads=worker_threads())
    det_cfg = worker_detector_device(det_cfg)
    t0 = time.perf_counter()
    detector = cached_detector(det_cfg, exported)
    layouts = None if layout_src is None else run_layouts(layout_src[0], det_cfg, tile_cfg, layout_src[1],
                                                          frame_offset)
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = {frame_offset + int(i): d for i, d in sweep_video(detector, clip_path, tile_cfg, frames=local_frames,
                                                            progress=False, layouts=layouts)}
    for f in local_frames:
        out.setdefault(frame_offset + int(f), PoseDetections.empty())
    save_detections(Path(out_path), out)
    return {"frames": len(local_frames), "sweep_s": time.perf_counter() - t0, "setup_s": setup_s,
            "device": det_cfg.device}


def worker_detector_device(det_cfg):
    """``det_cfg`` with this worker's own GPU for ``device="cuda"`` (worker k on
    ``cuda:<k mod GPUs>``; a Ray task on the one GPU Ray gave it); unchanged on the CPU."""
    if det_cfg.device == "cpu":
        return det_cfg
    from rangebench.detect.device import cuda_device_count
    from rangebench.schedule import device_for_worker, worker_index

    return replace(det_cfg, device=device_for_worker(det_cfg.device, worker_index(), cuda_device_count()))


def _unit_files(run_path: Path, key: dict):
    """The sweep's ``schedule.UnitFiles`` for detections of ``key`` (its digest names the
    folder; ``key.json`` says what its unit files were swept with)."""
    from rangebench.schedule import UnitFiles

    digest = hashlib.sha256(runio.to_json(key, indent=None).encode()).hexdigest()[:16]
    return UnitFiles(Path(run_path) / SWEEP_DIR / digest).open(key)


def _unit_file(unit) -> tuple[str]:
    """A sweep unit's one file (its last argument)."""
    return (unit.args[-1],)


def sweep_units(run, det_cfg, tile_cfg, frames: list[int], unit_dir: Path, exported: str | None = None,
                tiling=None) -> list:
    """``schedule.Unit`` s of ``SWEEP_UNIT_FRAMES`` evaluated frames within one clip each
    (``tiling``: an ``AdaptiveConfig``, or None for the uniform grid)."""
    from rangebench.schedule import Unit

    units = []
    for k, clip in enumerate(run.clips):
        local = [f - clip.frame_offset for f in frames if clip.frame_offset <= f < clip.frame_offset + clip.n_frames]
        for a in range(0, len(local), SWEEP_UNIT_FRAMES):
            chunk = local[a:a + SWEEP_UNIT_FRAMES]
            g0, g1 = chunk[0] + clip.frame_offset, chunk[-1] + clip.frame_offset
            units.append(Unit(f"frames {g0}-{g1}", sweep_frame_range,
                              (det_cfg, tile_cfg, str(clip.path), chunk, clip.frame_offset, exported,
                               None if tiling is None else (str(run.path), tiling),
                               str(unit_dir / f"frames_{g0:07d}.npz")), len(chunk)))
    return units


def sweep_sharded(run, det_cfg, tile_cfg, frames: list[int], key: dict, workers, show_progress: bool,
                  tiling=None):
    """Sweep ``frames`` of ``run`` on ``workers`` (``tiling``: adaptive layouts, each
    worker laying out its own frames); returns (detections by frame, the manifest's
    scale-out record: workers, per-unit timings, units reused)."""
    from rangebench.schedule import run_units

    store = _unit_files(run.path, key)
    exported = None
    if det_cfg.precision == "int8":  # quantised once here, on all the run's clips, not by each worker
        from rangebench.detect.int8 import int8_model

        exported = str(int8_model(det_cfg, [c.path for c in run.clips], tile_cfg)[0])
    units = sweep_units(run, det_cfg, tile_cfg, frames, store.folder, exported, tiling)
    todo = store.todo(units, _unit_file)
    label = f"sweep on {workers.label()}"
    with progress.task(f"{label} (0/{len(todo)} units)", total=len(frames), enabled=show_progress) as bar:
        bar.skip(sum(u.n_frames for u in units) - sum(u.n_frames for u in todo))
        finished = []

        def on_done(r):
            finished.append(r)
            bar.update(description=f"{label} ({len(finished)}/{len(todo)} units)")
            bar.advance(r.n_frames)

        results = run_units(todo, workers, on_done=on_done, running_dir=store.running)
    dets: dict[int, PoseDetections] = {}
    for u in units:  # unit order = frame order
        dets.update(load_detections(Path(u.args[-1])))
    for f in frames:
        dets.setdefault(f, PoseDetections.empty())
    record = {"workers": workers.describe(),
              "units": [{**r.timing(), "setup_s": round(r.value["setup_s"], 3), "device": r.value["device"]}
                        for r in results],
              "units_reused": len(units) - len(todo)}
    return dets, record


def sweep_serial(run, det_cfg, tile_cfg, frames: list[int], key: dict, show_progress: bool, tiler=None):
    """The sweep in this process with the unit files of ``sweep_sharded``, so that a
    killed serial eval resumes too: one decode pass and one progress bar per clip over
    the frames of the unfinished units; a unit's file is written as soon as the pass has
    gone beyond its last frame. ``tiler``: adaptive layouts (``detect.adaptive``).
    Returns detections by frame."""
    from rangebench.detect import sweep_video

    store = _unit_files(run.path, key)
    units = sweep_units(run, det_cfg, tile_cfg, frames, store.folder)
    todo = store.todo(units, _unit_file)
    for clip in run.clips:
        mine = [u for u in todo if u.args[2] == str(clip.path)]
        if not mine:
            continue
        pending = iter(mine)
        unit, acc = next(pending), {}

        def flush():
            for f in unit.args[3]:
                acc.setdefault(clip.frame_offset + int(f), PoseDetections.empty())
            save_detections(Path(unit.args[-1]), acc)

        local = [f for u in mine for f in u.args[3]]
        layouts = None if tiler is None else (lambda i, off=clip.frame_offset: tiler.layout(off + int(i)))
        for i, d in sweep_video(cached_detector(det_cfg), clip.path, tile_cfg, frames=local, progress=show_progress,
                                layouts=layouts):
            while int(i) > unit.args[3][-1]:
                flush()
                unit, acc = next(pending), {}
            acc[clip.frame_offset + int(i)] = d
        flush()
        for unit in pending:  # (none: every frame of a unit is yielded)
            acc = {}
            flush()
    dets: dict[int, PoseDetections] = {}
    for u in units:
        dets.update(load_detections(Path(u.args[-1])))
    for f in frames:
        dets.setdefault(f, PoseDetections.empty())
    return dets


def clear_units(run_path: Path) -> None:
    """Remove the unit files once ``detections.json`` holds them."""
    from rangebench.schedule import UnitFiles

    UnitFiles(Path(run_path) / SWEEP_DIR).clear()


# ----------------------------------------------------------------------------- cache, file, dispatch

def plain(obj):
    """JSON-plain copy (NaN -> None, numpy -> Python), as the outputs hold it."""
    return json.loads(runio.to_json(obj))


def detector_key(det_cfg, tile_cfg, stride: int, run, tiling=None) -> dict:
    """What the detections depend on; a cached ``detections.json`` is reused only when
    all of it is equal (the weights by content hash; ``tiling`` only when adaptive, so
    that runs evaluated before adaptive tiling existed keep their cached detections)."""
    from rangebench.detect.backend import resolve_model

    weights = resolve_model(det_cfg.model)
    sha = runio.file_sha256(weights) if weights.is_file() else "dir:" + hashlib.sha256(
        b"".join(p.read_bytes() for p in sorted(weights.glob("*")) if p.is_file())).hexdigest()
    detector = {k: v for k, v in asdict(det_cfg).items() if k != "trust_model_code"}  # not what detections depend on
    key = {"model": str(weights), "model_sha256": sha, "detector": detector, "tiles": asdict(tile_cfg),
           "stride": int(stride), "n_frames": run.n_frames,
           "videos": [{"file": c.path.name, "size": c.path.stat().st_size} for c in run.clips]}
    if tiling is not None:
        key["tiling"] = {"adaptive": asdict(tiling)}
    return key


def store_detections(run_dir: Path, results: list[dict], key: dict, tracker: str) -> None:
    """Write ``detections.json`` and, at once, the cache key with the file's hash into
    ``eval_manifest.json``, so that a crash later in the eval can never pair these
    detections with another key (a later eval reuses them only on an equal key)."""
    sha = rf.write_detections(run_dir, results)
    rf.write_eval_manifest(run_dir, {"detections_cache": {"key": key, "sha256": sha}, "tracker": tracker,
                                     "complete": False})


def cached_detections(run, key: dict, frames) -> dict[int, PoseDetections] | None:
    det_path, man_path = run.path / DETECTIONS, run.path / EVAL_MANIFEST
    if not det_path.exists() or not man_path.exists():
        return None
    try:
        man = read_json(man_path, "eval manifest")
        cache = man.get("detections_cache", {})
        if cache.get("key") != plain(key) or cache.get("sha256") != runio.file_sha256(det_path):
            return None
        dets = rf.read_detections(det_path)
        for f in frames:
            dets.setdefault(int(f), PoseDetections.empty())
        return dets
    except (RangebenchError, KeyError, TypeError, ValueError) as e:
        log.warning("ignoring the detections cache: %s", e)
        return None


def file_detections(path: Path, run, frames: list[int]) -> dict[int, PoseDetections]:
    """The detections of a COCO results file for the evaluated ``frames`` (every one gets
    an entry); a frame id outside the run is one error naming the file."""
    dets = rf.read_detections(Path(path))
    outside = sorted(f for f in dets if not 0 <= f < run.n_frames)
    if outside:
        raise file_error(path, f"holds detections of frame {outside[0]}, but the run has {run.n_frames} frames")
    keep = set(frames)
    out = {f: d for f, d in dets.items() if f in keep}
    for f in frames:
        out.setdefault(int(f), PoseDetections.empty())
    return out


def file_source(path: Path, run, stride: int) -> dict:
    """The cache key and ``detections_source`` of detections read from a file: the file and
    its content hash, so a later eval with a detector never takes them for its own sweep."""
    return {"detections_file": str(path), "sha256": runio.file_sha256(path), "stride": int(stride),
            "n_frames": run.n_frames}


def adaptive_tiler(run, det_cfg, tile_cfg, tiling):
    """The adaptive tiler of a run (layouts from its camera and poses), or None."""
    if tiling is None:
        return None
    from rangebench.detect.adaptive import tiler_for
    from rangebench.detect.backend import resolve_model

    return tiler_for(resolve_model(det_cfg.model), det_cfg.imgsz, run.camera, run.poses, tiling, tile_cfg,
                     warn=progress.message)


@dataclass(frozen=True)
class Detections:
    """The detections stage of eval: the evaluated frames' detections (``by_frame``), the
    cache ``key`` they are stored under, their ``source`` (``{"kind": "sweep" | "cache"}``
    or ``{"kind": "file", "file", "sha256"}``), the sweep's per-unit timings (``scale``,
    None unless swept on workers) and the adaptive ``tiler`` (None: the uniform grid)."""

    key: dict
    by_frame: dict[int, PoseDetections]
    source: dict
    scale: dict | None = None
    tiler: Any = None

    @property
    def kind(self) -> str:
        return self.source["kind"]

    @property
    def cached(self) -> bool:
        """Not swept by this eval (the run's cache or a given file)."""
        return self.kind != "sweep"


def run_detections(run, det_cfg, tile_cfg, frames: list[int], *, stride: int = 1, tiling=None,
                   detections_file: Path | None = None, reuse: bool = True, workers=None,
                   show_progress: bool = False) -> Detections:
    """The ``Detections`` of the evaluated ``frames``: from ``detections_file``, the run's
    cache (same key; ``reuse``) or a sweep."""
    if detections_file is not None:
        key = file_source(Path(detections_file), run, int(stride))
        source = {"kind": "file", "file": key["detections_file"], "sha256": key["sha256"]}
        return Detections(key, file_detections(Path(detections_file), run, frames), source)
    key = detector_key(det_cfg, tile_cfg, int(stride), run, tiling)
    tiler = adaptive_tiler(run, det_cfg, tile_cfg, tiling)
    dets = cached_detections(run, key, frames) if reuse else None
    if dets is not None:
        return Detections(key, dets, {"kind": "cache"}, None, tiler)
    dets, scale = sweep_frames(run, det_cfg, tile_cfg, frames, key, tiler, tiling=tiling, workers=workers,
                               show_progress=show_progress)
    return Detections(key, dets, {"kind": "sweep"}, scale, tiler)


def sweep_frames(run, det_cfg, tile_cfg, frames: list[int], key: dict, tiler=None, *, tiling=None, workers=None,
                 show_progress: bool = False):
    """The tiled sweep of the evaluated frames (``tiler``: adaptive layouts), on parallel
    ``workers`` when given (``sweep_sharded``; each lays out its own frames from
    ``tiling``), serially in the same unit files (a killed eval resumes); returns
    (detections, per-unit timings or None)."""
    exported = None
    if det_cfg.precision == "int8":  # quantised once, on all the run's clips (detect.int8)
        from rangebench.detect.int8 import int8_model

        exported = str(int8_model(det_cfg, [c.path for c in run.clips], tile_cfg)[0])
    if workers is not None and workers.parallel:
        # a model that does not load is one line before any unit runs (on the CPU: the GPUs may be the cluster's)
        cached_detector(replace(det_cfg, device="cpu"), exported)
        return sweep_sharded(run, det_cfg, tile_cfg, frames, key, workers, show_progress, tiling)
    cached_detector(det_cfg, exported)
    return sweep_serial(run, det_cfg, tile_cfg, frames, key, show_progress, tiler), None
