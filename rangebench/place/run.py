"""`rangebench place`: plan, composite sequence by sequence (resumable), write the run folder.

Each sequence is encoded to its own segment (``.segments/seq_<s>.mp4``) with its ground
truth part (``.segments/seq_<s>.json``, written after the video, so it marks the
sequence done). A rerun of the same command skips finished sequences; at the end the
segments are remuxed (no re-encode) into ``composite.mp4`` and the parts joined into
``ground_truth.json``. The plan is drawn from the seed before any pixel, so a resumed run
equals an uninterrupted one.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from pathlib import Path
from typing import Callable

import numpy as np

from rangebench import progress, runio
from rangebench import runfolder as rf
from rangebench.errors import RangebenchError
from rangebench.place.finish import finish_run
from rangebench.place.placer import Placer
from rangebench.place.config import PlaceConfig, default_bin_edges
from rangebench.place.plan import IntentDealer, PlanState, SequenceSpan, plan_sequence, sequence_spans
from rangebench.types import Placement

log = logging.getLogger(__name__)

SEGMENTS = rf.SEGMENTS


def cutouts_root() -> Path:
    from rangebench.env import PROJECT_ROOT

    return PROJECT_ROOT / "avatars" / "cutouts"


def available_cutouts(root: Path | None = None) -> list[dict]:
    """The shipped/user cutouts: ``[{"name", "path", "intent", "height_m"}]`` sorted by name."""
    root = root or cutouts_root()
    out = []
    if root.is_dir():
        for d in sorted(p for p in root.iterdir() if (p / "meta.json").exists()):
            meta = json.loads((d / "meta.json").read_text())
            out.append({"name": d.name, "path": str(d), "intent": meta.get("intent"),
                        "height_m": float(meta.get("height_m", 1.75))})
    return [c for c in out if c["intent"]]


def plan_run(scene, cfg: PlaceConfig, spans: list[SequenceSpan], cutouts: list[dict]) -> list[list[Placement]]:
    """Placements of every sequence, drawn from ``cfg.seed`` alone."""
    rng = np.random.default_rng([cfg.seed, 0x504C4143])  # "PLAC": a stream of its own
    edges = default_bin_edges()
    state = PlanState(np.zeros(len(edges) - 1, np.int64))
    dealer = IntentDealer(rng)
    return [plan_sequence(scene, s, cfg.characters, cfg.cutouts, cutouts, dealer, state, rng, edges) for s in spans]


def _resolve_folder(cfg: PlaceConfig, scene_name: str, out_dir) -> Path:
    return Path(out_dir) if out_dir else runio.runs_root() / cfg.default_run_name(scene_name)


def _check_resumable(folder: Path, cfg: PlaceConfig) -> None:
    state = folder / SEGMENTS / "run.json"
    if state.exists():
        prev = json.loads(state.read_text())
        if prev.get("fingerprint") != cfg.fingerprint():
            raise RangebenchError(f"{folder}: holds an unfinished run with other options; "
                                  f"rerun with the same options, choose another --out, or delete the folder")
    elif (folder / rf.MANIFEST).exists():
        prev = rf.read_json(folder / rf.MANIFEST, "run manifest")
        if prev.get("config_fingerprint") not in (None, cfg.fingerprint()):
            raise RangebenchError(f"{folder}: holds a finished run with other options; choose another --out "
                                  f"or delete the folder")


def _config_is_resort(scfg) -> bool:
    proc = getattr(scfg, "procedural", None)
    return getattr(proc, "world", None) == "resort" or getattr(scfg, "protocol", None) == "resort"


def is_resort(scene) -> bool:
    """Scenes of the Resort world (or configs saying ``protocol: resort``) follow the Resort protocol."""
    scfg = getattr(scene, "config", None)
    return scfg is not None and _config_is_resort(scfg)


def _finished_summary(folder: Path, cfg: PlaceConfig) -> dict | None:
    """The summary of a complete run of the same options in ``folder`` (a rerun is a no-op)."""
    m = folder / rf.MANIFEST
    if (folder / SEGMENTS).exists() or not m.exists():
        return None
    prev = rf.read_json(m, "run manifest")
    if prev.get("config_fingerprint") != cfg.fingerprint() or "summary" not in prev:
        return None
    if not all((folder / f).exists() for f in ("composite.mp4", rf.GROUND_TRUTH, rf.PLACEMENTS)):
        return None
    return prev["summary"]


def run_place(cfg: PlaceConfig, out_dir: str | Path | None = None, *, show_progress: bool = True,
              on_sequence_done: Callable[[int], None] | None = None, debug: Callable | None = None,
              scene=None, cutouts: list[dict] | None = None, workers=None) -> dict:
    """Run the Park placement protocol; returns the summary ``--json`` prints.

    ``on_sequence_done(index)`` is called after each sequence is safely on disk (tests
    use it to simulate a kill); ``debug(frame, source_rgb, composite_rgb, pairs, drawn)``
    sees every composited frame. Parallel ``workers`` (``rangebench.schedule.Workers``)
    composite park sequences as units of work (``place.shard``), with the same result.
    """
    t0 = time.perf_counter()
    if scene is None:
        from rangebench.scenes import load_scene_config, open_scene

        scfg = load_scene_config(cfg.scene)
        L = cfg.sequence_length or scfg.sequence_length
        if _config_is_resort(scfg):
            frames = int(round(cfg.resort_seconds * scfg.fps))
        else:
            frames = cfg.sequences * L if cfg.sequences else None
        scene = open_scene(scfg, size=cfg.size, frames=frames, progress=show_progress, workers=workers)
    t_scene = time.perf_counter() - t0
    folder = _resolve_folder(cfg, scene.name, out_dir)
    _check_resumable(folder, cfg)
    done = _finished_summary(folder, cfg)
    if done is not None:
        log.info("%s: already complete", folder)
        return done
    resort = is_resort(scene)
    L = cfg.sequence_length or scene.sequence_length
    cutouts = available_cutouts() if cutouts is None else cutouts
    spans = plan = None
    # plan first: a scene that cannot be placed on leaves no folder behind
    if resort:
        from rangebench.place.resort import plan_resort, run_resort

        plan = plan_resort(cfg, scene)
    else:
        spans = sequence_spans(scene.n_frames, L, cfg.sequences)
        plan = plan_run(scene, cfg, spans, cutouts)
    seg = folder / SEGMENTS
    seg.mkdir(parents=True, exist_ok=True)
    runio.write_json_atomic(seg / "run.json", {"fingerprint": cfg.fingerprint(), "config": cfg.to_dict()})
    if resort:
        if workers is not None and workers.parallel:
            log.info("resort clips are composited in this process; --workers/--ray apply to park sequences")
        res = run_resort(cfg, scene, folder, plan, show_progress=show_progress, on_sequence_done=on_sequence_done,
                         debug=debug)
        res["timings"]["scene_s"] = round(t_scene, 3)
        return res
    if workers is not None and workers.parallel:
        return _run_place_sharded(cfg, scene, folder, spans, plan, cutouts, workers, t_scene, show_progress)
    placer = Placer(scene, cfg, cutouts)
    timings = {"scene_s": round(t_scene, 3)}
    t_render = time.perf_counter()
    cpu0 = time.process_time()  # all threads of the process (decode, llvmpipe, x264): load-independent cost
    n_rendered = 0
    try:
        with progress.task(f"place {scene.name}", total=len(spans) * L, enabled=show_progress) as bar:
            for span, placements in zip(spans, plan):
                part_path = seg / f"seq_{span.index:04d}.json"
                video_path = seg / f"seq_{span.index:04d}.mp4"
                if part_path.exists() and video_path.exists():
                    bar.skip(L)
                    continue
                bar.update(description=f"place {scene.name} seq {span.index + 1}/{len(spans)}")
                part = placer.render_sequence(span, placements, video_path, debug=debug,
                                              progress_cb=bar.advance)
                runio.write_json_atomic(part_path, part, indent=None)
                n_rendered += span.frame_stop - span.frame_start
                if on_sequence_done is not None:
                    on_sequence_done(span.index)
    finally:
        placer.close()
    render_s = time.perf_counter() - t_render
    timings["stages_s"] = {k: round(v, 3) for k, v in placer.stage_s.items()}
    if n_rendered:
        timings["cpu_s_per_frame"] = round((time.process_time() - cpu0) / n_rendered, 4)
    timings.update(render_s=round(render_s, 3), frames_rendered=n_rendered,
                   frames_per_s=round(n_rendered / render_s, 3) if n_rendered and render_s > 0 else None)
    return finalize(folder, cfg, scene, spans, plan, timings)


def _run_place_sharded(cfg, scene, folder, spans, plan, cutouts, workers, t_scene, show_progress) -> dict:
    """The park sequences not finished yet, on ``workers``; then ``finalize`` as a serial run."""
    from rangebench.place.shard import place_sequences

    seg = folder / SEGMENTS
    L = spans[0].frame_stop - spans[0].frame_start
    todo = [(s, p) for s, p in zip(spans, plan)
            if not ((seg / f"seq_{s.index:04d}.json").exists() and (seg / f"seq_{s.index:04d}.mp4").exists())]
    t0 = time.perf_counter()
    label = f"place {scene.name} on {workers.kind} x{workers.processes}"
    with progress.task(f"{label} (0/{len(todo)} sequences)", total=len(spans) * L, enabled=show_progress) as bar:
        bar.skip((len(spans) - len(todo)) * L)
        finished = []

        def advance(k):
            finished.append(k)
            bar.update(description=f"{label} ({len(finished)}/{len(todo)} sequences)")
            bar.advance(k)

        res = place_sequences(scene, cfg, cutouts, todo, seg, workers, advance=advance)
    render_s = time.perf_counter() - t0
    n = res["frames"]
    timings = {"scene_s": round(t_scene, 3), "stages_s": {k: round(v, 3) for k, v in res["stage_s"].items()},
               "render_s": round(render_s, 3), "frames_rendered": n,
               "frames_per_s": round(n / render_s, 3) if n and render_s > 0 else None,
               "workers": workers.describe(), "units": res["units"]}
    if n:
        timings["cpu_s_per_frame"] = round(res["cpu_s"] / n, 4)
    return finalize(folder, cfg, scene, spans, plan, timings)


def finalize(folder: Path, cfg: PlaceConfig, scene, spans, plan, timings: dict) -> dict:
    """Join the park segments into the run folder's final files (all written atomically)."""
    from rangebench.video import concat_videos

    t0 = time.perf_counter()
    seg = folder / SEGMENTS
    parts = [json.loads((seg / f"seq_{s.index:04d}.json").read_text()) for s in spans]
    concat_videos([seg / f"seq_{s.index:04d}.mp4" for s in spans], folder / "composite.mp4")
    images = [im for p in parts for im in p["images"]]
    anns = [a for p in parts for a in p["annotations"]]
    placements = [p for seq in plan for p in seq]
    timings["concat_s"] = round(time.perf_counter() - t0, 3)
    sequences = [{"index": s.index, "frame_start": s.frame_start, "frame_stop": s.frame_stop} for s in spans]
    summary = finish_run(folder, cfg, scene, "park", list(range(spans[-1].frame_stop)), images, anns, placements,
                            sequences, timings, videos=[(folder / "composite.mp4", 0)])
    shutil.rmtree(seg, ignore_errors=True)
    return summary
