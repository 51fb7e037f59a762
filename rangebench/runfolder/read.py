"""Reading a run folder (``docs/run-folder.md``): ``load_run`` for eval and replay, and the
readers of its single files."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rangebench.camera import GeoReference
from rangebench.errors import RangebenchError, file_error
from rangebench.runfolder.formats import from_coco_results
from rangebench.runfolder.groundtruth import GroundTruthSet
from rangebench.runfolder.names import CAMERA, GROUND_TRUTH, MANIFEST, MANIFEST_FORMAT, METRICS_JSON, PLACEMENTS, POSES
from rangebench.types import CameraModel, CameraPose, PoseDetections


@dataclass(frozen=True)
class Clip:
    """One video of a run: ``path``, the global frame index of its first frame and its
    frame count."""

    path: Path
    frame_offset: int
    n_frames: int


@dataclass
class RunFolder:
    """What eval needs from a run folder. ``poses`` is None without ``poses.npz``,
    ``gt`` None without ``ground_truth.json`` (raw resort footage)."""

    path: Path
    manifest: dict
    protocol: str
    camera: CameraModel
    clips: list[Clip]
    sequences: list[tuple[int, int, int]]  # (index, frame_start, frame_stop)
    fps: float
    poses: list[CameraPose] | None = None
    t_s: np.ndarray | None = None
    gt: GroundTruthSet | None = None
    placements: list[dict] = field(default_factory=list)

    @property
    def n_frames(self) -> int:
        return sum(c.n_frames for c in self.clips)

    def clip_of(self, frame: int) -> Clip:
        for c in self.clips:
            if c.frame_offset <= frame < c.frame_offset + c.n_frames:
                return c
        raise RangebenchError(f"{self.path}: frame {frame} is in no clip of the run")


def read_json(path: Path, what: str, kind: type | None = None):
    """JSON from a run file; one clear line when it is missing, broken or not a ``kind``."""
    from rangebench.runio import read_json_doc

    return read_json_doc(path, what, kind)


def _load_gt(path: Path) -> GroundTruthSet:
    doc = read_json(path, "ground truth")
    if not (isinstance(doc, dict) and isinstance(doc.get("annotations"), list) and isinstance(doc.get("images"), list)):
        raise file_error(path, "expected a COCO document with 'images' and 'annotations' lists")
    for i, a in enumerate(doc["annotations"]):
        for k in ("id", "image_id", "bbox", "keypoints"):
            if k not in a:
                raise file_error(path, f"annotations[{i}] has no '{k}'")
        if len(a["keypoints"]) != 51 or len(a["bbox"]) != 4:
            raise file_error(path, f"annotations[{i}]: expected 4 bbox values and 51 keypoint values, got "
                                   f"{len(a['bbox'])} and {len(a['keypoints'])}")
    return GroundTruthSet(doc["images"], doc["annotations"])


def check_manifest_format(path: Path, man: dict) -> None:
    """One line when a manifest comes from a newer rangebench (or its version is no number)."""
    v = man.get("format_version", 1)
    if not isinstance(v, int) or isinstance(v, bool) or v < 1:
        raise file_error(path, f"format_version: expected a whole number >= 1, got {v!r}")
    if v > MANIFEST_FORMAT:
        raise file_error(path, f"format_version {v} is newer than this rangebench reads (format_version "
                               f"{MANIFEST_FORMAT}): update rangebench to read this run")


def manifest_sequences(path: Path, man: dict) -> list[tuple[int, int, int]]:
    """``(index, frame_start, frame_stop)`` of a manifest's ``sequences``, checked: a
    list of objects with whole-number fields, 0 <= frame_start < frame_stop."""
    seqs = man.get("sequences", [])
    if not isinstance(seqs, list):
        raise file_error(path, f"sequences: expected a list of {{index, frame_start, frame_stop}}, got "
                               f"{'an object' if isinstance(seqs, dict) else type(seqs).__name__}")
    out = []
    for k, s in enumerate(seqs):
        vals = [s.get(f) if isinstance(s, dict) else None for f in ("index", "frame_start", "frame_stop")]
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            raise file_error(path, f"sequences[{k}]: expected {{index, frame_start, frame_stop}} as whole numbers, "
                                   f"got {s!r}"[:300])
        if not 0 <= vals[1] < vals[2]:
            raise file_error(path, f"sequences[{k}]: expected 0 <= frame_start < frame_stop, got "
                                   f"{vals[1]}-{vals[2]}")
        out.append(tuple(vals))
    return out


def load_run(path: str | Path) -> RunFolder:
    """Load a run folder written by ``rangebench place`` (or a test) for ``eval``."""
    from rangebench.runfolder.commit import recover
    from rangebench.video import probe

    path = Path(path)
    if not path.is_dir():
        raise file_error(path, "run folder not found")
    recover(path, discard=False)  # an eval killed while committing its outputs: finish that
    man = read_json(path / MANIFEST, "run manifest", dict)
    check_manifest_format(path / MANIFEST, man)
    protocol = man.get("protocol", "park")  # eval checks it names a known protocol (runfolder knows none)
    if not isinstance(protocol, str):
        raise file_error(path / MANIFEST, f"protocol: expected a protocol name, got {protocol!r}")
    cam = read_camera(path / CAMERA)
    clips = []
    if man.get("clips"):
        for i, c in enumerate(man["clips"]):
            f = path / c.get("file", f"composite_{i}.mp4")
            info = probe(f)
            clips.append(Clip(f, int(c.get("frame_offset", 0)), int(c.get("n_frames", info["n_frames"]))))
    else:
        f = path / "composite.mp4"
        info = probe(f)
        clips.append(Clip(f, 0, info["n_frames"]))
    first = probe(clips[0].path)
    if (first["width_px"], first["height_px"]) != (cam.width_px, cam.height_px):
        raise file_error(clips[0].path, f"video is {first['width_px']}x{first['height_px']} but camera.json says "
                                        f"{cam.width_px}x{cam.height_px}")
    n = sum(c.n_frames for c in clips)
    seqs = manifest_sequences(path / MANIFEST, man)
    if not seqs:
        L = int(man.get("sequence_length", 120))
        seqs = [(i, a, min(a + L, n)) for i, a in enumerate(range(0, n, L))]
    run = RunFolder(path, man, protocol, cam, clips, seqs, float(man.get("fps", first["fps"])))
    if (path / POSES).exists():
        run.poses, run.t_s = read_poses(path / POSES, n, run.fps)
    if (path / GROUND_TRUTH).exists():
        run.gt = _load_gt(path / GROUND_TRUTH)
    if (path / PLACEMENTS).exists():
        run.placements = read_json(path / PLACEMENTS, "placements").get("placements", [])
    return run


def read_camera(path: Path) -> CameraModel:
    """The ``CameraModel`` of a ``camera.json`` (run or footage folder)."""
    try:
        return CameraModel.from_dict(read_json(path, "camera model"))
    except (KeyError, TypeError, ValueError) as e:
        raise file_error(path, f"not a camera model ({e})") from None


def read_geo_ref(path: Path) -> GeoReference:
    """The ``geo_ref`` of a ``camera.json``: where the scene's local ENU origin is on Earth."""
    g = read_json(path, "camera model").get("geo_ref")
    if not isinstance(g, dict) or "lat_deg" not in g or "lon_deg" not in g:
        raise file_error(path, "geo_ref: expected {'lat_deg', 'lon_deg', 'ground_alt_m'} "
                               "(needed to place live lat/lon in the scene)")
    return GeoReference(float(g["lat_deg"]), float(g["lon_deg"]), float(g.get("ground_alt_m", 0.0)))


def read_poses(path: Path, n: int, fps: float) -> tuple[list[CameraPose], np.ndarray]:
    """The first ``n`` camera poses of a ``poses.npz`` and their times ``t_s`` (n,) (from
    the file, else frame / ``fps``)."""
    try:
        z = np.load(path)
        R, P = z["R_world_from_cam"], z["position_m"]
        t_s = z["t_s"] if "t_s" in z else np.arange(len(P)) / fps
    except Exception as e:
        raise file_error(path, f"unreadable camera poses ({e.__class__.__name__}: {e})") from None
    if len(R) < n or len(P) < n:
        raise file_error(path, f"holds {min(len(R), len(P))} poses but the run has {n} frames")
    try:
        return [CameraPose(R[i], P[i]) for i in range(n)], t_s
    except ValueError as e:
        raise file_error(path, str(e)) from None


def read_detections(path: Path, what: str = "detections") -> dict[int, PoseDetections]:
    """``detections.json`` as ``{frame: PoseDetections}`` (frames without rows absent)."""
    rows = read_json(path, what)
    if not isinstance(rows, list):
        raise file_error(path, "expected a COCO results list")
    try:
        return from_coco_results(rows)
    except (KeyError, ValueError, TypeError) as e:
        raise file_error(path, f"not COCO keypoint results ({e})") from None


def read_metrics_rows(folder: Path) -> list[dict]:
    """The per-character rows of ``metrics.json`` ([] when eval has not run)."""
    path = Path(folder) / METRICS_JSON
    return read_json(path, "metrics").get("rows", []) if path.exists() else []


def expected_frames(run: RunFolder) -> tuple[int, str] | None:
    """How many frames the run says it has and where it says so (manifest ``n_frames``,
    else the last sequence's ``frame_stop``), or None when it does not say."""
    n = run.manifest.get("n_frames")
    if isinstance(n, int) and n > 0:
        return n, "manifest.json n_frames"
    stops = [int(s.get("frame_stop", 0)) for s in run.manifest.get("sequences", []) if isinstance(s, dict)]
    if stops and max(stops) > 0:
        return max(stops), "manifest.json sequences"
    return None


RERUN_CODECS = ("h264", "av1", "libdav1d", "libaom-av1")  # what Rerun's AssetVideo plays


def check_videos(run: RunFolder, for_rerun: bool = False) -> None:
    """Refuse, in one line naming both numbers, a run whose video(s) hold fewer or more
    frames than the run, one whose video does not decode, and (``for_rerun``) one whose
    codec cannot go into a Rerun recording: before any sweeping."""
    from rangebench.video import probe, read_frame

    exp = expected_frames(run)
    if exp is not None and exp[0] != run.n_frames:
        clip = run.clips[0].path if len(run.clips) == 1 else run.path
        what = "the video has" if len(run.clips) == 1 else f"the {len(run.clips)} videos have"
        raise file_error(clip, f"{what} {run.n_frames} frames but the run has {exp[0]} ({exp[1]}): the composite "
                               f"is cut short or from another run; rerun `rangebench place` or restore the video")
    for c in run.clips:
        if c.n_frames > 0:
            try:
                read_frame(c.path, 0)
            except RangebenchError as e:
                raise file_error(c.path, f"cannot be decoded ({str(e).split(': ', 1)[-1]}); "
                                         f"re-encode it as H.264 (libx264)") from None
        codec = probe(c.path)["codec"]
        if for_rerun and codec not in RERUN_CODECS:
            raise file_error(c.path, f"is {codec} video, which run.rrd cannot hold (Rerun plays H.264 or AV1): "
                                     f"re-encode it as H.264 or pass --no-rerun")

