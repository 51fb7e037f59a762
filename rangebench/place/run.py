"""`rangebench place`: one resumable loop over the jobs a protocol plans, then the run folder.

The scene's protocol (``rangebench.protocols``) plans the run as jobs: one sequence
(park) or one clip (resort) each. Each job is encoded to its own segment
(``.segments/<job>.mp4``) with its ground-truth part (``.segments/<job>.json``, written
after the video, so it marks the job done). A rerun of the same command skips finished
jobs; at the end the segments of each output video are remuxed (no re-encode) or
renamed into it and the parts joined into ``ground_truth.json``. The plan is drawn from
the seed before any pixel, so a resumed run equals an uninterrupted one.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path
from typing import Callable

from rangebench import progress, runio
from rangebench import runfolder as rf
from rangebench.errors import RangebenchError, field_error
from rangebench.place.config import PlaceConfig
from rangebench.place.finish import finish_run
from rangebench.place.jobs import Job, PlacePlan, job_done, job_files, render_job, segment_files
from rangebench.place.placer import Placer
from rangebench.protocols.base import Protocol

log = logging.getLogger(__name__)

SEGMENTS = rf.SEGMENTS


def cutouts_root() -> Path:
    from rangebench.env import PROJECT_ROOT

    return PROJECT_ROOT / "avatars" / "cutouts"


def available_cutouts(root: Path | None = None, kind: str = "any") -> list[dict]:
    """The shipped/user cutouts: ``[{"name", "path", "intent", "height_m", "series",
    "static", "source_view_elevation_deg"}]`` sorted by name; ``kind`` ``real`` /
    ``rendered`` keeps only the cutouts whose meta says so (``any``: all)."""
    from rangebench.bodies.cutout import series_of

    root = root or cutouts_root()
    out = []
    if root.is_dir():
        for d in sorted(p for p in root.iterdir() if (p / "meta.json").exists()):
            meta = json.loads((d / "meta.json").read_text())
            out.append({"name": d.name, "path": str(d), "intent": meta.get("intent"),
                        "height_m": float(meta.get("height_m", 1.75)), "series": series_of(meta),
                        "static": bool(meta.get("static", False)),
                        "source_view_elevation_deg": meta.get("source_view_elevation_deg")})
    out = [c for c in out if c["intent"] or c["static"]]
    if kind == "real":
        return [c for c in out if c["series"] == "real cutout"]
    if kind == "rendered":
        return [c for c in out if c["series"] == "rendered cutout"]
    return out


def _resolve_folder(cfg: PlaceConfig, scene_name: str, out_dir) -> Path:
    return Path(out_dir) if out_dir else runio.runs_root() / cfg.default_run_name(scene_name)


def _check_folder_path(folder: Path) -> None:
    """One line when the run folder (or a folder above it) is an existing file."""
    p = folder
    while not p.exists() and p != p.parent:
        p = p.parent
    if p.exists() and not p.is_dir():
        what = "is" if p == folder else f"cannot be made: {p} is"
        raise RangebenchError(f"{folder}: {what} an existing file, not a folder; choose another --out or move "
                              f"the file")


def _check_resumable(folder: Path, cfg: PlaceConfig) -> None:
    _check_folder_path(folder)
    state = folder / SEGMENTS / "run.json"
    if state.exists():
        prev = runio.read_json_doc(state, "resume state of an unfinished run")
        if prev.get("fingerprint") != cfg.fingerprint():
            raise RangebenchError(f"{folder}: holds an unfinished run with other options; "
                                  f"rerun with the same options, choose another --out, or delete the folder")
    elif (folder / rf.MANIFEST).exists():
        prev = rf.read_json(folder / rf.MANIFEST, "run manifest", dict)
        if prev.get("config_fingerprint") not in (None, cfg.fingerprint()):
            raise RangebenchError(f"{folder}: holds a finished run with other options; choose another --out "
                                  f"or delete the folder")


def folder_takes(folder: Path, cfg: PlaceConfig) -> bool:
    """Whether `place` with ``cfg`` may write ``folder``: new, empty, its own unfinished
    run (resumed) or its own finished one (a no-op); not a file, not a run of other
    options, not a damaged one."""
    try:
        _check_resumable(folder, cfg)
    except RangebenchError:
        return False
    return True


def _finished_summary(folder: Path, cfg: PlaceConfig) -> dict | None:
    """The summary of a complete run of the same options in ``folder`` (a rerun is a no-op)."""
    m = folder / rf.MANIFEST
    if (folder / SEGMENTS).exists() or not m.exists():
        return None
    prev = rf.read_json(m, "run manifest", dict)
    if prev.get("config_fingerprint") != cfg.fingerprint() or "summary" not in prev:
        return None
    if not all((folder / f).exists() for f in ("composite.mp4", rf.GROUND_TRUTH, rf.PLACEMENTS)):
        return None
    return prev["summary"]


def run_place(cfg: PlaceConfig, out_dir: str | Path | None = None, *, show_progress: bool = True,
              on_sequence_done: Callable[[int], None] | None = None, debug: Callable | None = None,
              protocol: Protocol | Callable[[object], Protocol], scene=None, cutouts: list[dict] | None = None,
              workers=None) -> dict:
    """Place characters on a scene's footage by its protocol; returns the summary ``--json`` prints.

    ``protocol``: the protocol, or the lookup that finds the one a scene config follows
    (``rangebench.protocols.for_scene``, which the caller hands in: place does not import
    the registry, which sits above the stages with the plugins).
    ``on_sequence_done(index)`` is called after each job is safely on disk (tests use it
    to simulate a kill); ``debug(frame, source_rgb, composite_rgb, pairs, drawn)`` sees
    every composited frame. Parallel ``workers`` (``rangebench.schedule.Workers``) run
    the jobs as units of work (``place.shard``), with the same result.
    """
    t0 = time.perf_counter()
    scfg = None
    if scene is None:
        from rangebench.scenes import load_scene_config

        scfg = load_scene_config(cfg.scene)
    folder = _resolve_folder(cfg, scfg.name if scene is None else scene.name, out_dir)
    _check_resumable(folder, cfg)  # a folder that cannot be resumed is refused before footage is rendered
    done = _finished_summary(folder, cfg)
    if done is not None:
        log.info("%s: already complete", folder)
        return done
    from rangebench.runfolder.lock import run_lock

    with run_lock(folder, "place", create=True):
        return _place_locked(cfg, folder, t0, scfg, scene, protocol, cutouts, workers, show_progress,
                             on_sequence_done, debug)


def _chosen(protocol: Protocol | Callable[[object], Protocol], scene_config) -> Protocol:
    """``protocol`` itself, or the one its lookup finds for ``scene_config``."""
    return protocol if isinstance(protocol, Protocol) else protocol(scene_config)


def _place_locked(cfg: PlaceConfig, folder: Path, t0: float, scfg, scene, protocol, cutouts, workers,
                  show_progress: bool, on_sequence_done, debug) -> dict:
    """``run_place`` once the folder's checks passed and its lock is held: footage, plan, jobs."""
    if scene is None:
        from rangebench.scenes import open_scene

        protocol = _chosen(protocol, scfg)
        scene = open_scene(scfg, size=cfg.size, frames=protocol.scene_frames(cfg, scfg), progress=show_progress,
                           workers=workers)
    protocol = _chosen(protocol, getattr(scene, "config", None))
    timings = {"scene_s": round(time.perf_counter() - t0, 3)}
    _check_resumable(folder, cfg)  # the lock holder before us may have changed it
    if cutouts is None:
        cutouts = available_cutouts(kind=cfg.cutout_source)
        if cfg.cutouts and not cutouts:
            raise field_error("cutout_source", f"{cfg.cutout_source}: no such cutouts in {cutouts_root()}")
    plan = protocol.plan(scene, cfg, cutouts)  # before any file: a scene that cannot be placed on leaves none
    seg = segment_files(folder / SEGMENTS).open({"fingerprint": cfg.fingerprint(), "config": cfg.to_dict()}).folder
    if workers is not None and workers.parallel:
        timings.update(_render_jobs_sharded(scene, cfg, cutouts, plan.jobs, seg, workers, show_progress))
    else:
        placer = Placer(scene, cfg, cutouts)
        try:
            timings.update(_render_jobs(placer, plan.jobs, seg, show_progress, on_sequence_done, debug))
        finally:
            placer.close()
    return finalize(folder, cfg, scene, protocol, plan, timings)


def _render_jobs(placer: Placer, jobs: list[Job], seg: Path, show_progress: bool,
                 on_sequence_done: Callable[[int], None] | None, debug: Callable | None) -> dict:
    """Composite every job not finished yet into its segment; returns the timings."""
    name = placer.scene.name
    t_render = time.perf_counter()
    cpu0 = time.process_time()  # all threads of the process (decode, llvmpipe, x264): load-independent cost
    n_rendered = 0
    with progress.task(f"place {name}", total=sum(j.n_frames for j in jobs), enabled=show_progress) as bar:
        for job in jobs:
            if job_done(job, seg):
                bar.skip(job.n_frames)
                continue
            bar.update(description=f"place {name} {job.label}")
            render_job(placer, job, seg, debug=debug, progress_cb=bar.advance)
            n_rendered += job.n_frames
            if on_sequence_done is not None:
                on_sequence_done(job.index)
    return _render_timings(placer.stage_s, time.perf_counter() - t_render, n_rendered,
                           time.process_time() - cpu0)


def _render_jobs_sharded(scene, cfg: PlaceConfig, cutouts: list[dict], jobs: list[Job], seg: Path, workers,
                         show_progress: bool) -> dict:
    """The jobs not finished yet, on ``workers``; returns the timings (with per-unit rows)."""
    from rangebench.place.shard import place_jobs

    todo = segment_files(seg).todo(jobs, job_files)
    t0 = time.perf_counter()
    label = f"place {scene.name} on {workers.label()}"
    with progress.task(f"{label} (0/{len(todo)} jobs)", total=sum(j.n_frames for j in jobs),
                       enabled=show_progress) as bar:
        bar.skip(sum(j.n_frames for j in jobs if j not in todo))
        finished = []

        def advance(k):
            finished.append(k)
            bar.update(description=f"{label} ({len(finished)}/{len(todo)} jobs)")
            bar.advance(k)

        res = place_jobs(scene, cfg, cutouts, todo, seg, workers, advance=advance)
    timings = _render_timings(res["stage_s"], time.perf_counter() - t0, res["frames"], res["cpu_s"])
    return {**timings, "workers": workers.describe(), "units": res["units"]}


def _render_timings(stage_s: dict, render_s: float, n_rendered: int, cpu_s: float) -> dict:
    timings = {"stages_s": {k: round(v, 3) for k, v in stage_s.items()}}
    if n_rendered:
        timings["cpu_s_per_frame"] = round(cpu_s / n_rendered, 4)
    timings.update(render_s=round(render_s, 3), frames_rendered=n_rendered,
                   frames_per_s=round(n_rendered / render_s, 3) if n_rendered and render_s > 0 else None)
    return timings


def finalize(folder: Path, cfg: PlaceConfig, scene, protocol, plan: PlacePlan, timings: dict) -> dict:
    """Join the segments into the run's videos and its final files (all written atomically)."""
    t0 = time.perf_counter()
    seg = folder / SEGMENTS
    parts = [json.loads((seg / f"{j.name}.json").read_text()) for j in plan.jobs]
    videos = _join_videos(plan, seg, folder)
    images = [im for p in parts for im in p["images"]]
    anns = [a for p in parts for a in p["annotations"]]
    timings["concat_s"] = round(time.perf_counter() - t0, 3)
    summary = finish_run(folder, cfg, scene, protocol.name, plan.frame_to_scene, images, anns, plan.placements,
                         plan.sequences, timings, extra=protocol.manifest_extra(plan, anns) or None, videos=videos,
                         warn_empty_bins=protocol.stratified_by_distance)
    segment_files(seg).clear()
    return summary


def _join_videos(plan: PlacePlan, seg: Path, folder: Path) -> list[tuple[Path, int]]:
    """Each output video from its jobs' segments (``PlacePlan.remux``). Returns
    ``[(path, global frame offset)]``."""
    from rangebench.video import concat_videos

    by_video: dict[str, list[Job]] = {}
    for j in plan.jobs:
        by_video.setdefault(j.video, []).append(j)
    out = []
    for video, js in by_video.items():
        segments = [seg / f"{j.name}.mp4" for j in js]
        if plan.remux:
            concat_videos(segments, folder / video)
        elif len(segments) == 1:
            os.replace(segments[0], folder / video)
        else:
            raise RangebenchError(f"{video}: {len(segments)} segments but the plan does not remux")
        out.append((folder / video, js[0].frame_offset))
    return out
