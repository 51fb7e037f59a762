"""``rangebench replay``: replay an evaluated run in step with live (or logged) MAVLink.

The replay stage sits beside evaluate: it reads the run folder (``rangebench.runfolder``),
takes the telemetry stream from ``rangebench.telemetry`` (pure I/O) and re-measures the
distances with ``rangebench.camera``.

For every frame of the run, once the telemetry has passed the frame's time, the camera
pose comes from the incoming stream (interpolated exactly as ``poses_for_frames`` does
offline), each detection's foot point is cast onto the ground with it and the live
distance recorded; the run's protocol scores the frame's subjects (``frame_scorer``:
Park matches every ground-truth character to the detections, IoU >= 0.3; Resort follows
the clip's subject with the central-person tracker) and each is binned by its live
distance into a rolling detection-rate table. Frames inside a telemetry gap longer than
1 s, before the first or after the last position, are counted but not placed.
"""

from __future__ import annotations

import bisect
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from rangebench import camera, progress
from rangebench import runfolder as rf
from rangebench.binning import assign_bins, bin_label, parse_bins
from rangebench.errors import RangebenchError, field_error, file_error
from rangebench.evaluate.matching import IOU_MATCH, visible_keypoints
from rangebench.protocols.base import FrameScorer, Protocol, SubjectScore
from rangebench.telemetry.live import LOST_AFTER_S, STALE_AFTER_S, LiveFeed, open_source
from rangebench.telemetry.log import GAP_S, SNAP_S, check_user_values, interpolate, user_sample
from rangebench.telemetry.streams import check_height_source
from rangebench.types import PoseDetections

log = logging.getLogger(__name__)


def detection_distances(cam, pose, dets: PoseDetections) -> np.ndarray:
    """Slant range (m) camera -> foot point of each detection (n,); NaN above the horizon."""
    if not len(dets):
        return np.zeros(0)
    return camera.pixel_to_ground(cam, pose, dets.foot_px()).slant_range_m


@dataclass
class ReplayConfig:
    """Options of ``rangebench replay``."""

    telemetry: str
    speed: float = 1.0  # file sources only
    time_offset_s: float = 0.0  # telemetry time of clip time 0
    until_s: float | None = None  # stop after this many wall seconds
    idle_end_s: float = LOST_AFTER_S  # end when nothing arrived for this long (after data started)
    first_packet_timeout_s: float = 30.0
    stale_after_s: float = STALE_AFTER_S
    lost_after_s: float = LOST_AFTER_S
    bins: str = "10m"
    rerun: str | None = None  # None | "spawn" | "save"
    rerun_path: Path | None = None
    baud: int = 57600
    show_table: bool = True
    tiling: object = None  # None: the run's detections.json; an AdaptiveConfig: sweep each frame from the live pose
    altitude_m: float | None = None  # user-given height flown, instead of the stream's
    pitch_deg: float | None = None  # user-given camera pitch, instead of the stream's gimbal
    height_source: str = "auto"  # auto | baro | gps | rangefinder (telemetry.streams.height_rule)

    def user_given(self) -> dict:
        return {k: float(v) for k, v in (("altitude_m", self.altitude_m), ("pitch_deg", self.pitch_deg))
                if v is not None}


@dataclass
class _Bins:
    edges: np.ndarray
    n: np.ndarray = None
    det: np.ndarray = None
    kpts: np.ndarray = None

    def __post_init__(self):
        k = len(self.edges) - 1
        self.n, self.det, self.kpts = np.zeros(k, int), np.zeros(k, int), np.zeros(k)

    def add(self, distance_m: float, detected: bool, n_kpts: float) -> None:
        b = int(assign_bins([distance_m], self.edges)[0])
        if b < 0:
            return
        self.n[b] += 1
        if detected:
            self.det[b] += 1
            self.kpts[b] += n_kpts

    def rows(self) -> list[dict]:
        out = []
        for b in range(len(self.n)):
            if not self.n[b]:
                continue
            lo, hi = float(self.edges[b]), float(self.edges[b + 1])
            out.append({"bin": bin_label(lo, hi), "lo_m": lo, "hi_m": hi, "n": int(self.n[b]),
                        "detected": int(self.det[b]), "detection_rate": float(self.det[b] / self.n[b]),
                        "mean_visible_kpts": float(self.kpts[b] / self.det[b]) if self.det[b] else math.nan})
        return out


@dataclass
class _Run:
    path: Path
    cam: object
    ref: camera.GeoReference
    t_s: np.ndarray
    poses: list | None
    dets: dict
    gt: object | None
    fps: float
    clips: list = field(default_factory=list)
    intent_pred: dict = field(default_factory=dict)  # (sequence, character_id) -> predicted intent (metrics.json)
    folder: rf.RunFolder | None = None  # the run folder as loaded (what the protocol scores from)
    eval_stride: int = 1  # eval swept every eval_stride-th frame from 0: the others have no detections

    def evaluated(self, frame: int) -> bool:
        return frame % self.eval_stride == 0


def load_replay_run(run_dir: str | Path) -> _Run:
    """What replay needs from a run folder (``docs/run-folder.md``)."""
    run = rf.load_run(run_dir)
    path = Path(run_dir)
    ref = rf.read_geo_ref(path / rf.CAMERA)
    dets = rf.read_detections(path / rf.DETECTIONS, "detections (run `rangebench eval` first)")
    n = run.n_frames
    t_s = np.asarray(run.t_s, float)[:n] if run.t_s is not None else np.arange(n) / run.fps
    intent_pred = {}
    for r in rf.read_metrics_rows(path):  # eval's per-character rows carry the intent prediction
        if r.get("intent_pred"):
            intent_pred[(int(r.get("sequence", 0)), int(r.get("character_id", -1)))] = r["intent_pred"]
    return _Run(path, run.camera, ref, t_s, run.poses, dets, run.gt, run.fps, run.clips, intent_pred, run,
                _eval_stride(path))


def _eval_stride(path: Path) -> int:
    """The ``--stride`` of the eval whose detections.json replay reads (its cache key in
    eval_manifest.json; 1 when the manifest does not say)."""
    man = path / rf.EVAL_MANIFEST
    if not man.exists():
        return 1
    doc = rf.read_json(man, "eval manifest")
    cache = doc.get("detections_cache") if isinstance(doc, dict) else None
    key = cache.get("key") if isinstance(cache, dict) else None
    stride = key.get("stride", 1) if isinstance(key, dict) else 1
    if not isinstance(stride, int) or isinstance(stride, bool) or stride < 1:
        raise file_error(man, f"detections_cache.key.stride: expected an integer >= 1, got {stride!r}")
    return stride


def _frame_state(feed: LiveFeed, t: float, flush: bool):
    """('ready', k0, k1) | ('wait',) | ('gap',) | ('before',) | ('after',) for telemetry time t."""
    P = feed.streams.pos.t
    if not P:
        return ("after",) if flush else ("wait",)
    if t < P[0] - SNAP_S:
        return ("before",)
    k = bisect.bisect_right(P, t + SNAP_S) - 1
    if abs(P[k] - t) <= SNAP_S:
        if flush or feed.settled(P[k]):
            return ("ready", k, k)
        return ("wait",)
    if k == len(P) - 1:
        return ("after",) if flush else ("wait",)
    if P[k + 1] - P[k] > GAP_S:
        return ("gap",)
    if flush or feed.settled(P[k + 1]):
        return ("ready", k, k + 1)
    return ("wait",)


def _table(bins: _Bins, feed: LiveFeed, placed: int, total: int):
    from rich.table import Table

    tt = feed.latest_t_s
    t = Table(title="live detection rate by distance",
              caption=f"link {feed.link.state} · frames {placed}/{total} · telemetry "
                      f"{'—' if tt is None else f'{tt:.2f} s'}")
    for c in ("distance", "GT seen", "detected", "rate", "kpts"):
        t.add_column(c, justify="right")
    for r in bins.rows():
        t.add_row(r["bin"] + " m", str(r["n"]), str(r["detected"]), f"{r['detection_rate']:.2f}",
                  "—" if not np.isfinite(r["mean_visible_kpts"]) else f"{r['mean_visible_kpts']:.1f}")
    return t


class _Replay:
    """State of one replay: the run, the live feed, the rolling bins and what was placed."""

    def __init__(self, run: _Run, cfg: ReplayConfig, feed: LiveFeed, rec, scorer: FrameScorer):
        self.run, self.cfg, self.feed, self.rec, self.scorer = run, cfg, feed, rec, scorer
        self.bins = _Bins(parse_bins(cfg.bins))
        self.per_frame: list[dict] = []
        self.track_d: dict[int, list[float]] = {}
        self.live_vs_recorded: list[float] = []
        n = len(run.t_s)
        self.counts = {"total": n, "placed": 0, "not_evaluated": 0, "in_gap": 0, "before_stream": 0, "after_stream": 0,
                       "not_reached": 0}
        self.sweeper = None if cfg.tiling is None else _live_sweeper(run, cfg.tiling)
        self.n_tiles = 0

    def place(self, i: int, k0: int, k1: int) -> None:
        """Frame ``i`` with the live pose interpolated between position samples k0, k1."""
        run, streams = self.run, self.feed.streams
        t_tel = float(run.t_s[i]) + self.cfg.time_offset_s
        a = streams.sample(k0)
        s = a if k0 == k1 else interpolate(a, streams.sample(k1), t_tel)
        s = user_sample(s, altitude_m=self.cfg.altitude_m, pitch_deg=self.cfg.pitch_deg)
        pose = camera.pose_from_telemetry(s, run.ref)
        layout = None
        if self.sweeper is None:
            dets = run.dets.get(i, PoseDetections.empty())
        else:  # what a drone would do: tiles laid out from the pose it has just received
            dets, layout = self.sweeper.detect(i, pose)
            self.n_tiles += len(layout.tiles)
        d = detection_distances(run.cam, pose, dets)
        nk = visible_keypoints(dets.kpt_conf) if len(dets) else np.zeros(0)
        tracks = {}
        for j in range(len(dets)):
            tid = int(dets.track_id[j])
            if tid >= 0 and np.isfinite(d[j]):
                tracks[str(tid)] = float(d[j])
                self.track_d.setdefault(tid, []).append(float(d[j]))
        row = {"frame": i, "t_s": float(run.t_s[i]), "telemetry_t_s": t_tel, "altitude_m": float(pose.position_m[2]),
               "detections_m": [float(v) for v in d], "tracks_m": tracks}
        row["gt"] = [self._score(s, pose, nk) for s in self.scorer(i, dets)]
        gt = self._ground_truth(i, pose) if run.gt is not None and self.rec is not None else None
        self.per_frame.append(row)
        self.counts["placed"] += 1
        if self.rec is not None:
            self._log(i, pose, dets, d, gt, row)
            if layout is not None:
                from rangebench.viz.eval_recording import log_adaptive_layout

                log_adaptive_layout(self.rec, i, layout, run.cam.width_px)

    def _score(self, s: SubjectScore, pose, nk: np.ndarray) -> dict:
        """One scored subject of the frame into the bins; its ``per_frame`` entry."""
        live = math.nan
        if s.foot_px is not None:
            live = float(camera.pixel_to_ground(self.run.cam, pose, np.array([s.foot_px], float)).slant_range_m[0])
        hit = s.det_idx >= 0
        self.bins.add(live, hit, float(nk[s.det_idx]) if hit else 0.0)
        if math.isfinite(s.recorded_distance_m) and math.isfinite(live):
            self.live_vs_recorded.append(live - s.recorded_distance_m)
        return {"character_id": s.character_id, "distance_m": live, "detected": hit,
                "visible_kpts": int(nk[s.det_idx]) if hit else 0, "intent": s.intent,
                "intent_pred": self.run.intent_pred.get((s.sequence, s.character_id))}

    def _ground_truth(self, i: int, pose):
        """The frame's ground truth for the recording: boxes, keypoints, labels with the live distance."""
        idx, xyxy, kxy, vis = self.run.gt.frame_arrays(i)
        anns = [self.run.gt.annotations[k] for k in idx]
        feet = np.array([a_.get("foot_px", [(b[0] + b[2]) / 2, b[3]]) for a_, b in zip(anns, xyxy)],
                        float).reshape(-1, 2)
        gd = camera.pixel_to_ground(self.run.cam, pose, feet).slant_range_m if len(feet) else np.zeros(0)
        labels = []
        for a_, g in zip(anns, gd):
            pred = self.run.intent_pred.get((int(a_.get("sequence", 0)), int(a_.get("character_id", -1))))
            labels.append(f"c{a_.get('character_id')} {a_.get('intent') or ''}" + (f" -> {pred}" if pred else "")
                          + f" {float(g):.1f} m")
        return xyxy, kxy, vis, labels, feet

    def _log(self, i, pose, dets, d, gt, row) -> None:
        from rangebench.viz.recording import DET

        rec = self.rec
        rec.log_camera(i, None, pose, float(self.run.t_s[i]))
        rec.log_pose_detections(DET, i, dets, extra_labels=[f"{v:.1f} m" if np.isfinite(v) else "" for v in d])
        if gt is not None:
            xyxy, kxy, vis, labels, feet = gt
            rec.log_ground_truth(i, xyxy, kxy, vis, labels, feet)
        if row["gt"]:
            rec.log_scalar("frame/live_detected_fraction", float(np.mean([g["detected"] for g in row["gt"]])),
                           frame=i)
        rec.log_scalar("frame/live_altitude_m", float(pose.position_m[2]), frame=i)

    def skip(self, kind: str) -> None:
        self.counts[{"gap": "in_gap", "before": "before_stream", "after": "after_stream"}[kind]] += 1


def _live_sweeper(run: _Run, tiling):
    """Detector + adaptive tiler sweeping the run's clips from the live poses."""
    from rangebench.detect import load_detector
    from rangebench.detect.adaptive import tiler_for
    from rangebench.detect.backend import DetectorConfig
    from rangebench.detect.sweep import LiveSweeper
    from rangebench.detect.tiling import TileConfig
    from rangebench.errors import file_error
    from rangebench.runfolder.read import read_json

    man = run.path / "eval_manifest.json"  # the detector (and tiles) the run was evaluated with, when known
    opts = read_json(man, "eval manifest").get("options", {}) if man.exists() else {}
    try:
        det_cfg = DetectorConfig(**opts["detector"]) if isinstance(opts.get("detector"), dict) else DetectorConfig()
        tile_cfg = TileConfig(**opts["tiles"]) if isinstance(opts.get("tiles"), dict) else TileConfig()
    except (TypeError, ValueError) as e:
        raise file_error(man, f"options.detector/tiles: {e}") from None
    det = load_detector(det_cfg)
    tiler = tiler_for(det.weights_path, det.cfg.imgsz, run.cam, None, tiling, tile_cfg)
    return LiveSweeper(det, [(c.path, c.frame_offset, c.n_frames) for c in run.clips], tiler, tile_cfg)


def replay(run_dir: str | Path, cfg: ReplayConfig, protocol: Protocol | Callable[[str], Protocol]) -> dict:
    """Replay a run against a telemetry source; writes ``replay.json`` into the run and
    returns its content. Ctrl-C ends the replay early and still writes the result.
    ``protocol``: the run's protocol, or the lookup by name (``rangebench.protocols.get``,
    which the caller hands in) of the one its manifest names; it scores each frame."""
    run = load_replay_run(run_dir)
    proto = protocol if isinstance(protocol, Protocol) else protocol(run.folder.protocol)
    scorer = proto.frame_scorer(run.folder, IOU_MATCH)
    check_user_values(cfg.telemetry, altitude_m=cfg.altitude_m, pitch_deg=cfg.pitch_deg)
    check_height_source(cfg.height_source)
    source = open_source(cfg.telemetry, speed=cfg.speed, baud=cfg.baud)
    feed = LiveFeed(source, stale_after_s=cfg.stale_after_s, lost_after_s=cfg.lost_after_s,
                    height_source=cfg.height_source)
    try:
        rec = _open_rerun(cfg, run)
    except BaseException:
        source.close()
        raise
    rp = _Replay(run, cfg, feed, rec, scorer)
    n = len(run.t_s)
    start = time.monotonic()
    end_reason = "all frames replayed"
    failure = None
    i = 0
    try:
        with _live_table(cfg) as live:
            last_draw = 0.0
            while i < n:
                feed.pump(0.05)
                now = time.monotonic()
                flush = False
                if cfg.until_s is not None and now - start >= cfg.until_s:
                    end_reason = f"--until-s {cfg.until_s:g} reached"
                    break
                if getattr(source, "ended", False):
                    flush, end_reason = True, "telemetry log ended"
                elif feed.last_packet_wall is not None and now - feed.last_packet_wall >= cfg.idle_end_s:
                    flush, end_reason = True, f"no telemetry for {cfg.idle_end_s:g} s"
                elif feed.first_packet_wall is None and now - start >= cfg.first_packet_timeout_s:
                    end_reason = f"no telemetry within {cfg.first_packet_timeout_s:g} s"
                    break
                while i < n:
                    st = _frame_state(feed, float(run.t_s[i]) + cfg.time_offset_s, flush)
                    if st[0] == "wait":
                        break
                    if st[0] == "ready" and rp.sweeper is None and not run.evaluated(i):
                        rp.counts["not_evaluated"] += 1  # eval's --stride skipped it: no detections, not a miss
                    elif st[0] == "ready":
                        rp.place(i, st[1], st[2])
                    else:
                        rp.skip(st[0])
                    i += 1
                if live is not None and now - last_draw > 0.5:
                    live.update(_table(rp.bins, feed, rp.counts["placed"], n))
                    last_draw = now
                if flush:
                    break
            if live is not None:
                live.update(_table(rp.bins, feed, rp.counts["placed"], n))
    except KeyboardInterrupt:
        end_reason = "interrupted"
    except Exception as e:  # what was replayed so far is still written, then the failure is named
        failure, end_reason = e, f"stopped at frame {i} of {n}: {e}"
        log.debug("replay stopped", exc_info=True)
        if rec is not None and hasattr(rec, "abort"):
            rec.abort()
        rec = None
    finally:
        source.close()
    rp.counts["not_reached"] = n - i
    feed.link.update(time.monotonic(), False, feed.latest_t_s)
    result = {"protocol": proto.name, **_result(rp, source, time.monotonic() - start, end_reason)}
    if rec is not None:
        _finish_rerun(rec, rp.bins, result)
        result["rerun"] = str(rec.path) if rec.path is not None else "spawn"
    rf.write_replay(run.path, result)
    if failure is not None:
        raise RangebenchError(f"replay {end_reason} (the frames replayed so far are in "
                              f"{run.path / rf.REPLAY})") from None
    return result


def _summary(v) -> dict:
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if not len(v):
        return {"n": 0, "min": None, "mean": None, "max": None}
    return {"n": int(len(v)), "min": float(v.min()), "mean": float(v.mean()), "max": float(v.max())}


def _result(rp: _Replay, source, wall_s: float, end_reason: str) -> dict:
    run, cfg, feed = rp.run, rp.cfg, rp.feed
    rows = rp.bins.rows()
    n_gt = int(sum(r["n"] for r in rows))
    n_det = int(sum(r["detected"] for r in rows))
    P = feed.streams.pos.t
    return {
        "run": str(run.path), "telemetry": getattr(source, "device", cfg.telemetry), "speed": cfg.speed,
        "time_offset_s": cfg.time_offset_s, "end_reason": end_reason, "wall_s": wall_s,
        "received": dict(sorted(source.stats.received.items())), "packets": source.stats.packets,
        "dropped": source.stats.dropped(), "bad_values": feed.streams.bad.to_dict(),
        "height": _height(feed, cfg), "user_given": cfg.user_given(),
        "link_state": feed.link.state, "link_changes": feed.link.changes,
        "telemetry_span_s": [P[0], P[-1]] if P else None,
        "frames": rp.counts,
        "tiling": {"mode": "uniform", "detections": "the run's detections.json"} if rp.sweeper is None else {
            "mode": "adaptive", "detections": "swept per frame with tiles laid out from the live pose",
            "config": asdict(cfg.tiling), "model": str(rp.sweeper.detector.weights_path),
            "mean_tiles_per_frame": round(rp.n_tiles / rp.counts["placed"], 2) if rp.counts["placed"] else None},
        "metrics": {
            "bins": cfg.bins, "per_bin": rows, "n_gt": n_gt, "n_detected": n_det,
            "detection_rate": n_det / n_gt if n_gt else None,
            "live_minus_recorded_distance_m": _summary(rp.live_vs_recorded),
            "tracks": [{"track_id": tid, "distance_m": _summary(v)} for tid, v in sorted(rp.track_d.items())],
        },
        "per_frame": rp.per_frame,
    }


def _height(feed: LiveFeed, cfg: ReplayConfig) -> dict:
    """Where the replay's heights came from: the stream's rule and rangefinder counts, or
    the user-given height."""
    out = feed.streams.summary()
    if cfg.height_source == "rangefinder" and not out["rangefinder"]["in_range"]:
        out["rule"] += " (no reading in range came: the barometric height was used)"
    if cfg.altitude_m is not None:
        out["rule"] = f"{cfg.altitude_m:g} m user-given (--altitude-m); the stream's heights are not used"
    return out


class _NoLive:
    def __enter__(self):
        return None

    def __exit__(self, *a):
        return False


def _live_table(cfg: ReplayConfig):
    console = progress.current().console
    if not cfg.show_table or console is None:
        return _NoLive()
    from rich.live import Live

    return Live(console=console, refresh_per_second=2, transient=False)


def _open_rerun(cfg: ReplayConfig, run: _Run):
    if cfg.rerun is None:
        return None
    from rangebench.viz.recording import open_recording

    if cfg.rerun == "save":
        if cfg.rerun_path is None:
            raise field_error("rerun", "'save' needs a path (e.g. replay.rrd)")
        rec = open_recording(cfg.rerun_path, name=f"replay {run.path.name}")
    elif cfg.rerun == "spawn":
        rec = open_recording(None, spawn=True, name=f"replay {run.path.name}")
    else:
        raise field_error("rerun", f"expected 'spawn' or 'save PATH', got {cfg.rerun!r}")
    rec.log_camera_model(run.cam)
    for c in run.clips:
        try:
            rec.log_video_asset(c.path, frame_offset=c.frame_offset)
        except RangebenchError as e:
            log.warning("%s", e)
    return rec


def _finish_rerun(rec, bins: _Bins, result: dict) -> None:
    for r in bins.rows():
        rec.log_scalar("bins/live_detection_rate", r["detection_rate"], range_m=r["lo_m"])
    lines = [f"# replay of {result['run']}", f"telemetry: `{result['telemetry']}` — {result['end_reason']}",
             f"frames placed {result['frames']['placed']}/{result['frames']['total']}",
             f"dropped: {result['dropped']}", "", "link changes:"]
    lines += [f"- {c['wall_s']:.2f} s: {c['from']} -> {c['to']}" for c in result["link_changes"]]
    rec.log_text("replay/summary", "\n".join(lines))
    rec.close()
