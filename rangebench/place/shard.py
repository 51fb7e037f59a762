"""The jobs of ``place`` (park sequences, resort clips) as units of work
(``rangebench.schedule``): each worker reopens the scene, composites its jobs into the
same ``.segments/<job>.mp4`` + ``<job>.json`` files a serial run writes, and the run is
finalized here as usual.

A job's pixels and ground truth depend only on the run's seed, its plan and its frames
(per-frame noise streams are seeded by the global frame index), so which worker
composites it, and in which order, does not change the run."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from rangebench.errors import field_error


def scene_spec(scene) -> tuple:
    """What a worker needs to reopen ``scene`` (picklable): (kind, config, folder)."""
    from rangebench.scenes.footage import ProceduralFootage

    cfg = getattr(scene, "config", None)
    if cfg is None:
        raise field_error("processes", "this scene was not opened from a scene config, so workers "
                              "cannot reopen it")
    if isinstance(scene, ProceduralFootage):
        return ("procedural", cfg, str(scene.folder))
    return ("user", cfg, None)


_worker_state: dict = {}


def _worker_placer(spec: tuple, cfg, cutouts: list[dict]):
    """The scene and ``Placer`` of this worker process (built once per run)."""
    from rangebench.place.placer import Placer

    key = (spec[0], spec[1].model_dump_json(), spec[2], cfg.fingerprint())
    if _worker_state.get("key") != key:
        old = _worker_state.pop("placer", None)
        if old is not None:
            old.close()
        kind, scfg, folder = spec
        if kind == "procedural":
            from rangebench.scenes.footage import ProceduralFootage

            scene = ProceduralFootage(scfg, Path(folder))
        else:
            from rangebench.scenes.user import UserFootage

            scene = UserFootage(scfg)
        _worker_state.update(key=key, placer=Placer(scene, cfg, cutouts))
    return _worker_state["placer"]


def place_job_unit(spec: tuple, cfg, cutouts: list[dict], job, seg_dir: str) -> dict:
    """Worker side: composite one job (``place.run.Job``) into ``seg_dir`` (video first, then
    its ground-truth part, which marks it done); returns its stage seconds and CPU seconds."""
    from rangebench.place.jobs import render_job

    t0 = time.perf_counter()
    placer = _worker_placer(spec, cfg, cutouts)
    setup_s = time.perf_counter() - t0
    before = dict(placer.stage_s)
    cpu0 = time.process_time()
    render_job(placer, job, Path(seg_dir))
    return {"stage_s": {k: placer.stage_s[k] - before.get(k, 0.0) for k in placer.stage_s},
            "cpu_s": time.process_time() - cpu0, "setup_s": setup_s}


def place_jobs(scene, cfg, cutouts: list[dict], todo: list, seg: Path, workers,
               advance: Callable[[int], None] | None = None) -> dict:
    """Composite the ``todo`` jobs on ``workers``; returns the summed ``stage_s``, ``cpu_s``,
    the frames done and the per-unit timing rows (in job order)."""
    from rangebench.place.jobs import segment_files
    from rangebench.schedule import Unit, run_units

    spec = scene_spec(scene)
    units = [Unit(f"{job.kind} {job.index}", place_job_unit, (spec, cfg, cutouts, job, str(seg)), job.n_frames)
             for job in todo]
    stage: dict[str, float] = {}
    cpu = [0.0]

    def on_done(r):
        for k, v in r.value["stage_s"].items():
            stage[k] = stage.get(k, 0.0) + v
        cpu[0] += r.value["cpu_s"]
        if advance is not None:
            advance(r.n_frames)

    results = run_units(units, workers, on_done=on_done, running_dir=segment_files(seg).running)
    return {"stage_s": stage, "cpu_s": cpu[0], "frames": sum(u.n_frames for u in units),
            "units": [{**r.timing(), "setup_s": round(r.value["setup_s"], 3)} for r in results]}
