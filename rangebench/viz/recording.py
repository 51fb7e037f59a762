"""Rerun recording helpers: the only module in rangebench that imports ``rerun``.

Entity layout (shared by eval, place previews and telemetry replay so that recordings
look the same everywhere):

- ``world``                         ENU, z up (static ``ViewCoordinates``)
- ``world/ground``                  ground grid (static line strips, z = 0)
- ``world/characters``              placed characters' ground anchors (points + labels)
- ``world/camera``                  drone camera: ``Transform3D`` (world-from-camera) per frame
- ``world/camera/image``            ``Pinhole`` (static, OpenCV RDF axes): the camera's image
                                    space below it (2D view origin)
- ``world/camera/image/video``      ``AssetVideo`` (static) + ``VideoFrameReference``
- ``world/camera/image/gt/...``     ground-truth boxes / keypoints / distance labels
- ``world/camera/image/det/...``    detected boxes / keypoints / track ids
- ``world/camera/image/tiles``      the sweep's tile grid (static)
- ``metrics/...``                   scalars (per frame on ``frame``, per bin on ``range_m``)

Timelines: ``frame`` (sequence, composite frame index), ``time`` (duration, seconds of
the clip) and ``range_m`` (sequence, lower bin edge in metres, for per-bin metrics).

Labels: one per character (at its ground-truth foot point: id, series, distance,
detected or missed, intent) and a score per detection; keypoint names are not drawn
(``show_labels=False``) but the annotation context still names each keypoint on hover,
and so do the 3D character anchors.

Keypoints are logged one instance per entity (``.../kpts/<slot>``, ground truth
``.../gt/kpts/c<character id>``) because the viewer draws skeleton edges between all
points of one entity that share a class id; an entity that a frame no longer uses is
cleared so that no stale skeleton stays on screen.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from rangebench.errors import RangebenchError, file_error
from rangebench.types import COCO_KEYPOINTS, COCO_SKELETON, CameraModel, CameraPose, PoseDetections

log = logging.getLogger(__name__)

APP_ID = "rangebench"
FRAME = "frame"
TIME = "time"
RANGE = "range_m"

CAMERA = "world/camera"
IMAGE = "world/camera/image"
VIDEO = "world/camera/image/video"
GT = "world/camera/image/gt"
DET = "world/camera/image/det"
TILES = "world/camera/image/tiles"
CHARACTERS = "world/characters"
GROUND = "world/ground"
METRICS = "metrics"

PERSON_CLASS_ID = 1
GT_COLOR = (40, 220, 90)  # green, like the paper's GT-vs-YOLO figure
DET_COLOR = (235, 60, 50)  # red
# by series (matplotlib C0 / C1 / C2 / C7 / C3, as in the figure); "cutout": runs made before series existed
SOURCE_COLORS = {"avatar": (31, 119, 180), "real cutout": (255, 127, 14), "rendered cutout": (44, 160, 44),
                 "cutout": (127, 127, 127), "real": (214, 39, 40)}


class Recording:
    """One Rerun recording (file or live viewer) with rangebench's entity layout.

    Remembers how many keypoint slots each entity used so that ``log_pose_detections``
    and ``log_ground_truth`` can clear the ones a later frame no longer needs.
    """

    def __init__(self, stream: "rr.RecordingStream", path: Path | None):
        self.stream = stream
        self.path = path
        self._slots: dict[str, int] = {}
        self._keys: dict[str, set[str]] = {}

    # --------------------------------------------------------------------- time
    def set_frame(self, frame: int, t_s: float | None = None) -> None:
        """Set the ``frame`` (and, when given, ``time``) timeline for what follows."""
        self.stream.set_time(FRAME, sequence=int(frame))
        if t_s is not None:
            self.stream.set_time(TIME, duration=float(t_s))

    def log(self, entity: str, *archetypes, static: bool = False) -> None:
        """Pass-through to ``RecordingStream.log`` for callers with their own entities."""
        self.stream.log(entity, *archetypes, static=static)

    # --------------------------------------------------------------------- static scene
    def log_annotation_context(self) -> None:
        """COCO person class with its 17 keypoint names and skeleton, logged once (static)
        at the root so that every keypoint entity below uses it."""
        desc = rr.ClassDescription(
            info=rr.AnnotationInfo(id=PERSON_CLASS_ID, label="person"),
            keypoint_annotations=[rr.AnnotationInfo(id=i, label=n) for i, n in enumerate(COCO_KEYPOINTS)],
            keypoint_connections=[(a - 1, b - 1) for a, b in COCO_SKELETON],
        )
        self.stream.log("/", rr.AnnotationContext([desc]), static=True)
        self.stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def log_camera_model(self, cam: CameraModel, image_plane_distance_m: float = 4.0) -> None:
        """The drone camera's intrinsics as a static ``Pinhole`` at ``world/camera/image``
        (OpenCV x-right y-down z-forward, Rerun's RDF); the extrinsics sit one level up so
        that pose and projection never compete for one entity."""
        self.stream.log(IMAGE, rr.Pinhole(image_from_camera=cam.K, resolution=[cam.width_px, cam.height_px],
                                           camera_xyz=rr.ViewCoordinates.RDF,
                                           image_plane_distance=image_plane_distance_m), static=True)

    def log_camera(self, frame: int, cam: CameraModel | None, pose: CameraPose, t_s: float | None = None) -> None:
        """Camera pose of one frame (``Transform3D`` world-from-camera); the pinhole too
        when ``cam`` is given and it has not been logged yet."""
        if cam is not None and CAMERA not in self._slots:
            self.log_camera_model(cam)
            self._slots[CAMERA] = 0
        self.set_frame(frame, t_s)
        self.stream.log(CAMERA, rr.Transform3D(translation=pose.position_m, mat3x3=pose.R_world_from_cam))

    def log_camera_path(self, poses: Sequence[CameraPose], frames: Sequence[int] | None = None,
                        t_s: Sequence[float] | None = None) -> None:
        """All camera poses at once (one column send: fast for thousands of frames) and the
        flight path as a static line."""
        frames = np.arange(len(poses)) if frames is None else np.asarray(frames, dtype=np.int64)
        if not len(poses):
            return
        pos = np.stack([p.position_m for p in poses])
        R = np.stack([p.R_world_from_cam for p in poses])
        indexes = [rr.TimeColumn(FRAME, sequence=frames)]
        if t_s is not None:
            indexes.append(rr.TimeColumn(TIME, duration=np.asarray(t_s, float)))
        self.stream.send_columns(CAMERA, indexes=indexes,
                                 columns=rr.Transform3D.columns(translation=pos, mat3x3=R.reshape(-1, 9)))
        self.stream.log("world/flight_path", rr.LineStrips3D([pos], colors=[(200, 200, 200)], radii=0.05),
                        static=True)

    def log_ground(self, center_xy_m=(0.0, 0.0), half_extent_m: float = 100.0, step_m: float = 10.0) -> None:
        """A ground grid (static) on z = 0 around ``center_xy_m``."""
        cx, cy = (float(v) for v in center_xy_m)
        ticks = np.arange(-half_extent_m, half_extent_m + 1e-9, step_m)
        strips = [[[cx + t, cy - half_extent_m, 0.0], [cx + t, cy + half_extent_m, 0.0]] for t in ticks]
        strips += [[[cx - half_extent_m, cy + t, 0.0], [cx + half_extent_m, cy + t, 0.0]] for t in ticks]
        self.stream.log(GROUND, rr.LineStrips3D(strips, colors=[(110, 140, 90)], radii=0.03), static=True)

    def log_character_anchors(self, anchors_m, labels: Sequence[str], sources: Sequence[str] | None = None,
                              frame: int | None = None) -> None:
        """Characters' ground anchors (n, 3) as 3D points, coloured by series, labelled on
        hover only (drawn, the labels of distant characters pile up); static unless
        ``frame`` is given (a sequence's placements at its first frame)."""
        a = np.atleast_2d(np.asarray(anchors_m, float))
        colors = [SOURCE_COLORS.get(s, (200, 200, 200)) for s in (sources or ["avatar"] * len(a))]
        arch = rr.Points3D(a, labels=list(labels), colors=colors, radii=1.0, show_labels=False)
        if frame is None:
            self.stream.log(CHARACTERS, arch, static=True)
        else:
            self.set_frame(frame)
            self.stream.log(CHARACTERS, arch)

    def log_tile_grid(self, tiles_xyxy_px, full_frame: bool = False) -> None:
        """The sweep's tile rectangles (n, 4) in pixels, static."""
        t = np.atleast_2d(np.asarray(tiles_xyxy_px, float))
        if not t.size:
            return
        self.stream.log(TILES, rr.Boxes2D(array=t, array_format=rr.Box2DFormat.XYXY,
                                          labels=[f"tile:{i}" for i in range(len(t))],
                                          colors=[(255, 255, 255, 45)], radii=1.0, show_labels=False),
                        static=True)

    def log_tile_layout(self, frame: int, tiles_xyxy_px, labels: Sequence[str], skipped_xyxy_px,
                        skipped_labels: Sequence[str]) -> None:
        """One frame's adaptive tiles (n, 4) px with their band/scale labels, and the
        bands of foot rows no tile sweeps (m, 4) px, labelled with why."""
        self.set_frame(frame)
        t = np.asarray(tiles_xyxy_px, float).reshape(-1, 4)
        self.stream.log(TILES, rr.Boxes2D(array=t, array_format=rr.Box2DFormat.XYXY, labels=list(labels),
                                          colors=[(255, 255, 255, 70)], radii=1.0, show_labels=False))
        k = np.asarray(skipped_xyxy_px, float).reshape(-1, 4)
        self.stream.log(f"{TILES}/not_swept", rr.Boxes2D(array=k, array_format=rr.Box2DFormat.XYXY,
                                                         labels=list(skipped_labels), colors=[(255, 80, 80, 60)],
                                                         radii=2.0, show_labels=True))

    def log_video_asset(self, path: str | Path, frames: Sequence[int] | None = None,
                        frame_offset: int = 0, entity: str = VIDEO, clear_after: bool = False) -> np.ndarray:
        """The composite clip as a static ``AssetVideo`` with one ``VideoFrameReference``
        per video frame on the ``frame`` timeline (``frame_offset`` + video frame index).
        ``clear_after``: clear the reference after the clip's last frame (several clips
        on one timeline, each at its own ``entity``). Returns the video's frame
        timestamps in ns (n,). Needs H.264 (or AV1) in mp4."""
        path = Path(path)
        if not path.exists():
            raise file_error(path, "video file not found")
        try:
            asset = rr.AssetVideo(path=path)
            ts_ns = np.asarray(asset.read_frame_timestamps_nanos(), dtype=np.int64)
        except Exception as e:  # rerun raises plain RuntimeError/ValueError for unsupported files
            raise file_error(path, f"not a video Rerun can read (needs H.264/AV1 mp4): {e}") from None
        self.stream.log(entity, asset, static=True)
        idx = np.arange(len(ts_ns)) if frames is None else np.asarray(frames, dtype=np.int64)
        idx = idx[idx < len(ts_ns)]
        self.stream.send_columns(entity, indexes=[rr.TimeColumn(FRAME, sequence=idx + int(frame_offset))],
                                 columns=rr.VideoFrameReference.columns_nanos(ts_ns[idx]))
        if clear_after:
            self.set_frame(int(frame_offset) + len(ts_ns))
            self.stream.log(entity, rr.Clear(recursive=False))
        return ts_ns

    # --------------------------------------------------------------------- per frame
    def _log_keypoint_slots(self, entity: str, kpt_xy_px: np.ndarray, keep: np.ndarray, color,
                            keys: Sequence | None = None) -> None:
        """One ``Points2D`` per instance under ``entity/<key>`` (key: slot index, or e.g.
        the character id for a stable per-person entity); keys used in the previous call
        but not in this one are cleared once."""
        n = len(kpt_xy_px)
        keys = [str(k) for k in (range(n) if keys is None else keys)]
        for i, key in enumerate(keys):
            k = np.flatnonzero(keep[i])
            if not len(k):
                self.stream.log(f"{entity}/{key}", rr.Clear(recursive=False))
                continue
            self.stream.log(f"{entity}/{key}", rr.Points2D(kpt_xy_px[i, k], keypoint_ids=k,
                                                            class_ids=PERSON_CLASS_ID, colors=[color], radii=2.0,
                                                            show_labels=False))
        for key in sorted(self._keys.get(entity, set()) - set(keys)):
            self.stream.log(f"{entity}/{key}", rr.Clear(recursive=False))
        self._keys[entity] = set(keys)

    def log_pose_detections(self, entity: str, frame: int, dets: PoseDetections, kpt_conf_min: float = 0.5,
                            color=DET_COLOR, extra_labels: Sequence[str] | None = None) -> None:
        """Detections of one frame: boxes labelled with their score (plus ``extra_labels[i]``
        when given, e.g. replay's live distance) at ``entity/boxes`` and keypoints with
        confidence > ``kpt_conf_min`` at ``entity/kpts/<slot>``. ``entity`` is e.g. ``DET``."""
        self.set_frame(frame)
        labels = []
        for i in range(len(dets)):
            lab = f"{dets.score[i]:.2f}"
            if extra_labels is not None and extra_labels[i]:
                lab += f" {extra_labels[i]}"
            labels.append(lab)
        if len(dets):
            class_ids = [PERSON_CLASS_ID] * len(dets)
            self.stream.log(f"{entity}/boxes", rr.Boxes2D(array=dets.xyxy_px, array_format=rr.Box2DFormat.XYXY,
                                                          labels=labels, class_ids=class_ids, colors=[color],
                                                          radii=1.5))
        else:
            self.stream.log(f"{entity}/boxes", rr.Clear(recursive=False))
        self._log_keypoint_slots(f"{entity}/kpts", dets.kpt_xy_px, dets.kpt_conf > kpt_conf_min, color)

    def log_ground_truth(self, frame: int, xyxy_px, kpt_xy_px, kpt_vis, labels: Sequence[str],
                         foot_px=None, entity: str = GT, keys: Sequence | None = None) -> None:
        """Ground truth of one frame: boxes (n, 4), keypoints (n, 17, 2) with COCO
        visibility (n, 17) (v > 0 drawn) and foot points (n, 2) carrying the one label
        drawn per character (e.g. ``"c3 avatar 42 m"``; on the box without feet). ``keys``
        (n,): per-person keypoint entity names (e.g. ``"c3"``), stable across frames;
        default the instance index."""
        self.set_frame(frame)
        xyxy = np.asarray(xyxy_px, float).reshape(-1, 4)
        kxy = np.asarray(kpt_xy_px, float).reshape(-1, 17, 2)
        vis = np.asarray(kpt_vis).reshape(-1, 17)
        if len(xyxy):
            # the label is drawn once, at the foot point (box labels wrap to the box width:
            # unreadable on a distant person); the box shows it on hover
            self.stream.log(f"{entity}/boxes", rr.Boxes2D(array=xyxy, array_format=rr.Box2DFormat.XYXY,
                                                          labels=list(labels), colors=[GT_COLOR], radii=1.0,
                                                          class_ids=[PERSON_CLASS_ID] * len(xyxy),
                                                          show_labels=foot_px is None))
            if foot_px is not None:
                self.stream.log(f"{entity}/feet", rr.Points2D(np.asarray(foot_px, float).reshape(-1, 2),
                                                              labels=list(labels), colors=[GT_COLOR], radii=3.0,
                                                              show_labels=True))
        else:
            self.stream.log(f"{entity}/boxes", rr.Clear(recursive=False))
            self.stream.log(f"{entity}/feet", rr.Clear(recursive=False))
        self._log_keypoint_slots(f"{entity}/kpts", kxy, vis > 0, GT_COLOR, keys)

    def log_scalar(self, name: str, value: float, frame: int | None = None, range_m: float | None = None) -> None:
        """One scalar under ``metrics/<name>`` on the frame or range timeline (NaN skipped)."""
        if value is None or not np.isfinite(value):
            return
        if frame is not None:
            self.set_frame(frame)
        if range_m is not None:
            if frame is None:  # a per-bin value belongs to no frame
                self.stream.reset_time()
            self.stream.set_time(RANGE, sequence=int(round(range_m)))
        self.stream.log(f"{METRICS}/{name}", rr.Scalars(float(value)))

    def log_bar_chart(self, name: str, values, lo_m, width_m, color=(31, 119, 180)) -> None:
        """A static per-bin bar chart at ``metrics/bins/<name>``: bar i spans
        ``lo_m[i] .. lo_m[i] + width_m[i]`` (NaN values drawn as 0)."""
        v = np.nan_to_num(np.asarray(values, float), nan=0.0)
        self.stream.log(f"{METRICS}/bins/{name}", rr.BarChart(v, abscissa=np.asarray(lo_m, float),
                                                             widths=np.asarray(width_m, float), color=color),
                        static=True)

    def log_text(self, entity: str, text: str, static: bool = True) -> None:
        """A markdown document (e.g. the run summary)."""
        self.stream.log(entity, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=static)

    def close(self) -> None:
        """Flush and close the sink; a file sink is complete after this."""
        self.stream.flush()
        self.stream.disconnect()

    def abort(self) -> None:
        """Stop without completing (a file sink's partial file is removed)."""
        self.stream.disconnect()


def default_blueprint(bar_charts: Iterable[str] = ()) -> "rrb.Blueprint":
    """Left: the drone video with its overlays, per-frame counts below it. Right: the
    summary text (the answer in words), the per-bin bar charts (``metrics/bins/<name>``
    entities, one tab each) and the 3D world with the camera's flight path."""
    bars = [rrb.BarChartView(origin=f"{METRICS}/bins/{b}", name=b.replace("_", " ").replace("/", " · "))
            for b in bar_charts]
    right = [rrb.TextDocumentView(origin="summary", name="summary")]
    if bars:
        right.append(rrb.Tabs(*bars))
    right.append(rrb.Spatial3DView(origin="world", name="3D: flight path (grey), characters (dots)"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin=IMAGE, name="drone video: green = ground truth, red = detections"),
                rrb.TimeSeriesView(origin=f"{METRICS}/frame", name="per frame"),
                row_shares=[4, 1],
            ),
            rrb.Vertical(*right, row_shares=[2, 2, 3] if bars else [2, 3]),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def open_recording(path: str | Path | None = None, *, spawn: bool = False, name: str = "rangebench",
                   blueprint: "rrb.Blueprint | None" = None) -> Recording:
    """A new recording written to ``path`` (a ``.rrd`` file) or sent to a spawned viewer.

    The COCO annotation context is logged right away. Call ``close()`` at the end; the
    file is written to ``<path>.partial`` and renamed then, so that a crash never leaves
    a truncated ``run.rrd``.
    """
    import uuid

    stream = rr.RecordingStream(APP_ID, recording_id=str(uuid.uuid4()))
    bp = blueprint if blueprint is not None else default_blueprint()
    final = None
    if path is not None:
        final = Path(path)
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.with_name(final.name + ".partial")
        stream.set_sinks(rr.FileSink(str(tmp)), default_blueprint=bp)
    elif spawn:
        stream.spawn(default_blueprint=bp)
    else:
        raise RangebenchError("open_recording: give a path or spawn=True")
    stream.send_recording_name(name)
    rec = _FileRecording(stream, final) if final is not None else Recording(stream, None)
    rec.log_annotation_context()
    return rec


class _FileRecording(Recording):
    def close(self) -> None:
        import os

        tmp = self.path.with_name(self.path.name + ".partial")
        try:
            super().close()
        except RuntimeError as e:  # rerun's file-writer thread stopped (e.g. the disk filled up)
            self.abort()
            raise _writer_error(tmp, e) from None
        os.replace(tmp, self.path)

    def abort(self) -> None:
        try:
            self.stream.disconnect()
        finally:
            self.path.with_name(self.path.name + ".partial").unlink(missing_ok=True)


def _writer_error(tmp: Path, e: Exception) -> Exception:
    """What stopped rerun's file writer: "no space left" when the disk is (nearly) full,
    which rerun itself does not say."""
    import errno
    import shutil

    try:
        free = shutil.disk_usage(tmp.parent).free
    except OSError:
        free = None
    if free is not None and free < 1 << 20:
        return OSError(errno.ENOSPC, "No space left on device", str(tmp.with_name(tmp.name.removesuffix(".partial"))))
    return RangebenchError(f"{tmp.with_name(tmp.name.removesuffix('.partial'))}: the Rerun file writer failed ({e})")


# ------------------------------------------------------------------------- reading back

def read_entities(path: str | Path) -> dict[str, dict]:
    """``{entity_path: {"rows": n, "static": bool, "timelines": [...]}}`` of a recording
    (first recording store), summed over chunks. For tests and ``view --info``."""
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.exists():
        raise file_error(path, "recording not found")
    if path.stat().st_size == 0:
        raise file_error(path, "empty recording (0 bytes): the run that wrote it did not finish; rerun it")
    out: dict[str, dict] = {}
    try:
        chunks = list(RrdReader(path).stream())
    except (RuntimeError, OSError, ValueError) as e:
        raise file_error(path, f"not a readable Rerun recording ({str(e).splitlines()[0][:200]})") from None
    for chunk in chunks:
        e = out.setdefault(chunk.entity_path, {"rows": 0, "static": False, "timelines": set()})
        e["rows"] += chunk.num_rows
        e["static"] = e["static"] or chunk.is_static
        e["timelines"].update(chunk.timeline_names)
    for e in out.values():
        e["timelines"] = sorted(e["timelines"])
    return out


def component_values(path: str | Path, component: str) -> dict[str, list]:
    """``{entity_path: [value per row, ...]}`` of one component column of a recording,
    e.g. ``"Points2D:show_labels"`` or ``"Boxes2D:labels"`` (rows without it: None)."""
    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.exists():
        raise file_error(path, "recording not found")
    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        rb = chunk.to_record_batch()
        if component in rb.schema.names:
            out.setdefault(chunk.entity_path, []).extend(rb.column(component).to_pylist())
    return out


def blueprint_view_count(path: str | Path) -> int:
    """Number of views in the recording's default blueprint (0 without one)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    bps = reader.blueprints()
    if not bps:
        return 0
    ents = {c.entity_path for c in reader.stream(store=bps[0])}
    return sum(1 for e in ents if e.startswith("/view/") and e.count("/") == 2)


def verify_rrd(path: str | Path) -> tuple[bool, str]:
    """Run ``rerun rrd verify`` on a file: (ok, output)."""
    import subprocess

    exe = rerun_executable()
    r = subprocess.run([str(exe), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=300)
    return r.returncode == 0, (r.stdout + r.stderr).strip()


def rerun_executable() -> Path:
    """The ``rerun`` CLI/viewer that ships with the installed rerun-sdk (same version)."""
    import shutil
    import sys

    cand = Path(sys.executable).parent / "rerun"
    if cand.exists():
        return cand
    found = shutil.which("rerun")
    if found:
        return Path(found)
    raise RangebenchError("the rerun executable was not found next to this Python or on PATH (pip install rerun-sdk)")
