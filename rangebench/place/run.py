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
import queue
import shutil
import threading
import time
from dataclasses import asdict, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np

from rangebench import camera as geo
from rangebench import progress, runio
from rangebench.errors import RangebenchError
from rangebench.place import groundtruth as gtmod
from rangebench.place.blend import FootageLook
from rangebench.place.characters import AvatarCharacter, CutoutCharacter, CutoutFrames
from rangebench.place.compose import compose_frame
from rangebench.place.config import PlaceConfig, bin_labels, default_bin_edges
from rangebench.place.plan import IntentDealer, PlanState, SequenceSpan, plan_sequence, per_bin_counts, sequence_spans
from rangebench.types import GroundTruthInstance, Placement

log = logging.getLogger(__name__)

SEGMENTS = ".segments"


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


class _Prefetch:
    """Decode frames in a background thread (PyAV releases the GIL while decoding)."""

    def __init__(self, it, depth: int = 4):
        self._q: queue.Queue = queue.Queue(depth)
        self._t = threading.Thread(target=self._run, args=(it,), daemon=True)
        self._t.start()

    def _run(self, it):
        try:
            for item in it:
                self._q.put(item)
            self._q.put(None)
        except BaseException as e:  # handed to the consumer
            self._q.put(e)

    def __iter__(self):
        while True:
            item = self._q.get()
            if item is None:
                return
            if isinstance(item, BaseException):
                raise item
            yield item


class _Encoder:
    """Encode frames in a background thread so compositing and x264 overlap."""

    def __init__(self, writer):
        self.writer = writer
        self._q: queue.Queue = queue.Queue(4)
        self._err: BaseException | None = None
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self):
        while True:
            f = self._q.get()
            if f is None:
                return
            try:
                if self._err is None:
                    self.writer.write(f)
            except BaseException as e:
                self._err = e

    def write(self, frame):
        if self._err is not None:
            raise self._err
        self._q.put(frame)

    def finish(self):
        self._q.put(None)
        self._t.join()
        if self._err is not None:
            raise self._err


def _instance(frame: int, p: Placement, layer, drawn, cam, pose, tiles) -> GroundTruthInstance | None:
    """Ground truth of one drawn character in one frame; None when no part is in the image."""
    box = drawn.xyxy_px or drawn.full_xyxy_px
    if box is None:
        return None
    foot = np.asarray(layer.foot_m, float)
    pf = geo.project(cam, pose, foot[None])
    dist = float(geo.slant_range_m(pose, foot[None])[0])
    ground = float(np.hypot(*(foot[:2] - pose.position_m[:2])))
    alt = float(pose.position_m[2] - foot[2])
    hpx = float(geo.person_height_px(cam, pose, foot[None], p.height_m)[0])
    area = float(drawn.alpha.sum())
    return GroundTruthInstance(
        frame=frame, character_id=p.character_id, sequence=p.sequence, source=p.source, intent=p.intent,
        xyxy_px=box, kpt_xy_px=np.nan_to_num(layer.kpt_xy_px), kpt_vis=drawn.kpt_vis,
        foot_px=(float(pf.uv_px[0, 0]), float(pf.uv_px[0, 1])), distance_m=dist, ground_range_m=ground,
        altitude_m=alt, pixel_height=hpx, fits_in_tile=gtmod.fits_in_tile(box, tiles),
        occluded_fraction=drawn.occluded_fraction, extra={"area_px": area})


class Placer:
    """Holds what a run shares across sequences: scene, bodies, renderer, look."""

    def __init__(self, scene, cfg: PlaceConfig, cutouts: list[dict]):
        from rangebench.render import Light, Renderer

        self.scene, self.cfg = scene, cfg
        self.cam = scene.camera
        stats = scene.color_stats() if hasattr(scene, "color_stats") else {}
        self.look = FootageLook.from_stats(stats)
        self.sun = np.asarray(scene.sun_direction_world, float)
        self.light = Light(direction_world=tuple(self.sun), intensity=float(stats.get("light_intensity", 3.0)),
                           ambient=float(stats.get("light_ambient", 0.35)))
        self.renderer = Renderer()
        self.tiles = gtmod.sweep_tiles(self.cam.width_px, self.cam.height_px)
        self._cutouts = {c["name"]: c for c in cutouts}
        self._cutout_frames: dict[str, CutoutFrames] = {}
        self._body = None
        self._occluders = None
        # where the time goes (seconds): decode/encode wait, character layers, compositing
        self.stage_s = {"decode_wait": 0.0, "layers": 0.0, "compose": 0.0, "encode_wait": 0.0}

    def _occluder_fn(self, frame: int, pose):
        if self._occluders is None:
            from rangebench.place.occluders import OccluderDepth

            meshes = self.scene.occluder_meshes()
            self._occluders = OccluderDepth(meshes) if meshes else False
        if self._occluders is False:
            return None
        od = self._occluders
        return lambda vp, max_depth_m=np.inf: od.depth(self.cam, pose, vp, max_depth_m)

    def body(self):
        if self._body is None:
            from rangebench.bodies import get_body

            self._body = get_body(self.cfg.body)
        return self._body

    def character(self, p: Placement, n_frames: int, path_m=None):
        if p.source == "cutout":
            if p.asset not in self._cutout_frames:
                from rangebench.bodies import load_cutout

                self._cutout_frames[p.asset] = CutoutFrames.from_cutout(load_cutout(self._cutouts[p.asset]["path"]))
            return CutoutCharacter(p, self._cutout_frames[p.asset])
        from rangebench.bodies import generate_motion

        motion = generate_motion(p.intent, seed=self.cfg.seed * 100003 + p.character_id, n_frames=n_frames,
                                 fps=self.scene.fps)
        posed = self.body().pose(motion, height_m=p.height_m, palette_seed=self.cfg.seed * 7919 + p.character_id)
        return AvatarCharacter(p, posed, self.renderer, self.light, path_m)

    def render_sequence(self, span: SequenceSpan, placements: list[Placement], video_path: Path,
                        frames_iter=None, debug: Callable | None = None, progress_cb: Callable | None = None,
                        frame_offset: int = 0, sequence_of: Callable[[int], int] | None = None,
                        paths: dict | None = None, video_name: str = "composite.mp4") -> dict:
        """Composite scene frames ``span`` into ``video_path``; returns its ground-truth part.

        ``frame_offset`` maps scene frames to the run's global frame index (resort clips
        reuse the scene's frames); ``sequence_of(global_frame)`` its sequence;
        ``paths[character_id]`` an optional per-frame anchor path (n, 3)."""
        from rangebench.video import VideoWriter

        paths = paths or {}
        chars = [self.character(p, span.frame_stop - span.frame_start, paths.get(p.character_id)) for p in placements]
        cam = self.cam
        images, anns = [], []
        dist_sum: dict[int, list[float]] = {p.character_id: [] for p in placements}
        it = frames_iter if frames_iter is not None else _Prefetch(self.scene.frames(span.frame_start, span.frame_stop))
        with VideoWriter(video_path, self.scene.fps, cam.width_px, cam.height_px, crf=self.cfg.crf,
                         preset=self.cfg.preset) as writer:
            enc = _Encoder(writer)
            try:
                clock = time.perf_counter
                t_wait = clock()
                for i, frame in it:
                    t_a = clock()
                    self.stage_s["decode_wait"] += t_a - t_wait
                    pose = self.scene.poses[i]
                    g = i + frame_offset
                    rng = np.random.default_rng([self.cfg.seed, g])  # per frame: resume-safe
                    pairs = [(p, c.layer(i, cam, pose)) for p, c in zip(placements, chars)]
                    pairs = [(p, l) for p, l in pairs if l is not None]
                    layers = [l for _, l in pairs]
                    t_b = clock()
                    out, drawn = compose_frame(frame, cam, pose, layers, self._occluder_fn(i, pose), self.sun,
                                               self.look, rng, inplace=debug is None)
                    t_c = clock()
                    enc.write(out)
                    t_d = clock()
                    self.stage_s["layers"] += t_b - t_a
                    self.stage_s["compose"] += t_c - t_b
                    self.stage_s["encode_wait"] += t_d - t_c
                    seq = sequence_of(g) if sequence_of else span.index
                    images.append(gtmod.image_entry(g, seq, cam.width_px, cam.height_px, video_name))
                    for (p, layer), d in zip(pairs, drawn):
                        inst = _instance(g, replace(p, sequence=seq), layer, d, cam, pose, self.tiles)
                        if inst is None:
                            continue
                        ann = gtmod.annotation(inst)
                        anns.append(ann)
                        dist_sum[p.character_id].append(inst.distance_m)
                    if debug is not None:
                        debug(g, frame, out, pairs, drawn)
                    if progress_cb is not None:
                        progress_cb()
                    t_wait = clock()
            finally:
                t_f = time.perf_counter()
                enc.finish()
                self.stage_s["encode_wait"] += time.perf_counter() - t_f
        mean_d = {cid: (float(np.mean(v)) if v else None) for cid, v in dist_sum.items()}
        return {"sequence": span.index, "images": images, "annotations": anns, "mean_distance_m": mean_d}

    def close(self):
        self.renderer.close()
        if self._occluders:
            self._occluders.close()


def _resolve_folder(cfg: PlaceConfig, scene_name: str, out_dir) -> Path:
    return Path(out_dir) if out_dir else runio.runs_root() / cfg.default_run_name(scene_name)


def _check_resumable(folder: Path, cfg: PlaceConfig) -> None:
    state = folder / SEGMENTS / "run.json"
    if state.exists():
        prev = json.loads(state.read_text())
        if prev.get("fingerprint") != cfg.fingerprint():
            raise RangebenchError(f"{folder}: holds an unfinished run with other options; "
                                  f"rerun with the same options, choose another --out, or delete the folder")
    elif (folder / "manifest.json").exists():
        prev = json.loads((folder / "manifest.json").read_text())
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
    m = folder / "manifest.json"
    if (folder / SEGMENTS).exists() or not m.exists():
        return None
    prev = json.loads(m.read_text())
    if prev.get("config_fingerprint") != cfg.fingerprint() or "summary" not in prev:
        return None
    if not all((folder / f).exists() for f in ("composite.mp4", "ground_truth.json", "placements.json")):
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
    summary = finish_common(folder, cfg, scene, "park", list(range(spans[-1].frame_stop)), images, anns, placements,
                            sequences, timings, videos=[(folder / "composite.mp4", 0)])
    shutil.rmtree(seg, ignore_errors=True)
    return summary


def finish_common(folder: Path, cfg: PlaceConfig, scene, protocol: str, frame_to_scene: list[int], images: list,
                  anns: list, placements: list[Placement], sequences: list[dict], timings: dict,
                  extra: dict | None = None, videos: list | None = None) -> dict:
    """Write ground_truth.json, placements.json, camera.json, poses.npz, config.yaml,
    place.rrd and manifest.json (last: its presence marks the run complete).
    ``frame_to_scene[g]``: the scene frame under global frame ``g``."""
    import yaml

    t0 = time.perf_counter()
    doc = gtmod.coco_document(images, anns, {"description": f"rangebench place {scene.name} seed {cfg.seed}",
                                             "scene": scene.name, "seed": cfg.seed, "protocol": protocol})
    runio.write_json_atomic(folder / "ground_truth.json", doc, indent=None)
    dists: dict[int, list[float]] = {}
    for a in anns:
        dists.setdefault(int(a["character_id"]), []).append(float(a["distance_m"]))
    mean_d = {k: float(np.mean(v)) for k, v in dists.items()}
    per_bin = per_bin_counts(placements, mean_d)
    pl = []
    for p in placements:
        d = asdict(p)
        d[p.source if p.source == "cutout" else "motion"] = p.asset
        d["mean_distance_m"] = mean_d.get(p.character_id)
        pl.append(d)
    runio.write_json_atomic(folder / "placements.json", {"placements": pl, "per_bin": per_bin,
                                                         "bin_labels": bin_labels()})
    cam, g = scene.camera, scene.geo_ref
    runio.write_json_atomic(folder / "camera.json", {**cam.to_dict(), "geo_ref": {
        "lat_deg": g.lat_deg, "lon_deg": g.lon_deg, "ground_alt_m": g.ground_alt_m}})
    poses = [scene.poses[i] for i in frame_to_scene]
    with runio.atomic_path(folder / "poses.npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, R_world_from_cam=np.stack([p.R_world_from_cam for p in poses]),
                     position_m=np.stack([p.position_m for p in poses]),
                     t_s=np.asarray(frame_to_scene, float) / float(scene.fps))
    scfg = getattr(scene, "config", None)
    src = None
    if scfg is not None:
        from rangebench.scenes.config import config_source

        src = config_source(scfg)
    runio.write_text_atomic(folder / "config.yaml", yaml.safe_dump(
        {"protocol": protocol, "scene": scene.name, "scene_config": str(src or cfg.scene),
         **cfg.to_dict()}, sort_keys=False))
    counts = {"avatar": sum(p.source == "avatar" for p in placements),
              "cutout": sum(p.source == "cutout" for p in placements)}
    rrd = None
    try:
        from rangebench.viz.placement import write_place_recording

        rrd = write_place_recording(folder / "place.rrd", cam, poses, float(scene.fps), placements, doc,
                                    videos or [])
    except ImportError:
        log.warning("rerun recording skipped: rangebench.viz.placement is not available")
    timings["finalize_s"] = round(time.perf_counter() - t0, 3)
    n = len(frame_to_scene)
    manifest = {"protocol": protocol, "scene": scene.name, "scene_folder": str(scene.folder), "seed": cfg.seed,
                "config_fingerprint": cfg.fingerprint(), "git_revision": runio.git_revision(),
                "versions": runio.versions(), "size": [cam.width_px, cam.height_px], "fps": scene.fps,
                "n_frames": n, "sequence_length": cfg.sequence_length or scene.sequence_length,
                "sequences": sequences, "counts": counts, "timings": timings, **(extra or {}),
                "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    empty = [lab for lab, c in per_bin.items() if c["total"] == 0]
    if empty and protocol == "park":
        log.warning("distance bins without characters: %s", ", ".join(empty))
    summary = {"run": str(folder), "protocol": protocol, "scene": scene.name, "seed": cfg.seed, "n_frames": n,
               "n_sequences": len(sequences), "n_annotations": len(anns), "counts": counts, "per_bin": per_bin,
               "empty_bins": empty, "recording": str(rrd) if rrd else None, "timings": timings}
    if extra and extra.get("clips"):
        summary["clips"] = extra["clips"]
    manifest["summary"] = summary
    runio.write_json_atomic(folder / "manifest.json", manifest)
    return summary
