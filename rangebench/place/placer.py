"""Compositing one sequence: the characters of its placements drawn into the scene's
frames (decode and encode overlapped in threads), with each frame's ground truth."""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np

from rangebench import camera
from rangebench.place import groundtruth as gtmod
from rangebench.place.blend import FootageLook
from rangebench.place.characters import AvatarCharacter, CutoutCharacter, CutoutFrames
from rangebench.place.compose import compose_frame
from rangebench.place.config import PlaceConfig
from rangebench.place.plan import SequenceSpan
from rangebench.types import GroundTruthInstance, Placement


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


def _instance(frame: int, p: Placement, layer, drawn, cam, pose) -> GroundTruthInstance | None:
    """Ground truth of one drawn character in one frame; None when no part is in the image."""
    box = drawn.xyxy_px or drawn.full_xyxy_px
    if box is None:
        return None
    foot = np.asarray(layer.foot_m, float)
    pf = camera.project(cam, pose, foot[None])
    dist = float(camera.slant_range_m(pose, foot[None])[0])
    ground = float(np.hypot(*(foot[:2] - pose.position_m[:2])))
    alt = float(pose.position_m[2] - foot[2])
    hpx = float(camera.person_height_px(cam, pose, foot[None], p.height_m)[0])
    area = float(drawn.alpha.sum())
    extra = {"area_px": area, **gtmod.view_fields(p, alt, ground)}
    return GroundTruthInstance(
        frame=frame, character_id=p.character_id, sequence=p.sequence, source=p.source, intent=p.intent,
        xyxy_px=box, kpt_xy_px=np.nan_to_num(layer.kpt_xy_px), kpt_vis=drawn.kpt_vis,
        foot_px=(float(pf.uv_px[0, 0]), float(pf.uv_px[0, 1])), distance_m=dist, ground_range_m=ground,
        altitude_m=alt, pixel_height=hpx,
        occluded_fraction=drawn.occluded_fraction, extra=extra)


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
        from rangebench.place.motion_source import avatar_motion

        motion = avatar_motion(self.cfg, p.intent, p.character_id, n_frames, self.scene.fps)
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
                        inst = _instance(g, replace(p, sequence=seq), layer, d, cam, pose)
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
