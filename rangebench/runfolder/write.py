"""Writing the files of a run folder (``docs/run-folder.md``), each atomically."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from rangebench import runio
from rangebench.camera import GeoReference
from rangebench.runfolder.formats import metrics_csv
from rangebench.runfolder.names import (
    CONFIG,
    DETECTIONS,
    EVAL_MANIFEST,
    GROUND_TRUTH,
    MANIFEST,
    METRICS_CSV,
    METRICS_JSON,
    PLACEMENTS,
    REPLAY,
    STUDY,
    TRACKS,
)
from rangebench.types import CameraModel, CameraPose


def write_camera(path: Path, cam: CameraModel, geo_ref: GeoReference) -> None:
    """``camera.json``: the camera model plus ``geo_ref`` {lat_deg, lon_deg, ground_alt_m}."""
    runio.write_json_atomic(path, {**cam.to_dict(), "geo_ref": {
        "lat_deg": geo_ref.lat_deg, "lon_deg": geo_ref.lon_deg, "ground_alt_m": geo_ref.ground_alt_m}})


def write_poses(path: Path, poses: Sequence[CameraPose], t_s) -> None:
    """``poses.npz``: ``R_world_from_cam`` (N, 3, 3), ``position_m`` (N, 3), ``t_s`` (N,)."""
    with runio.atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, R_world_from_cam=np.stack([p.R_world_from_cam for p in poses]),
                     position_m=np.stack([p.position_m for p in poses]), t_s=np.asarray(t_s, float))


def write_config(folder: Path, doc: dict) -> None:
    """``config.yaml``: the resolved place options, in the given key order."""
    import yaml

    runio.write_text_atomic(Path(folder) / CONFIG, yaml.safe_dump(doc, sort_keys=False))


def write_ground_truth(folder: Path, doc: dict) -> None:
    runio.write_json_atomic(Path(folder) / GROUND_TRUTH, doc, indent=None)


def write_placements(folder: Path, doc: dict) -> None:
    runio.write_json_atomic(Path(folder) / PLACEMENTS, doc)


def write_manifest(folder: Path, doc: dict) -> None:
    """``manifest.json``, written last by place: its presence marks a complete run."""
    runio.write_json_atomic(Path(folder) / MANIFEST, doc)


def write_detections(folder: Path, results: list[dict]) -> str:
    """``detections.json`` (COCO results rows); returns the file's sha256."""
    path = Path(folder) / DETECTIONS
    runio.write_json_atomic(path, results, indent=None)
    return runio.file_sha256(path)


def write_tracks(folder: Path, doc: dict) -> None:
    runio.write_json_atomic(Path(folder) / TRACKS, doc, indent=None)


def write_metrics(folder: Path, result: dict, rows: list[dict], table: list[dict]) -> None:
    """``metrics.csv`` (the binned ``table``) and ``metrics.json`` (``result`` + ``rows``)."""
    runio.write_text_atomic(Path(folder) / METRICS_CSV, metrics_csv(table))
    runio.write_json_atomic(Path(folder) / METRICS_JSON, dict(result, rows=rows))


def write_eval_manifest(folder: Path, doc: dict) -> None:
    runio.write_json_atomic(Path(folder) / EVAL_MANIFEST, doc)


def write_study(folder: Path, doc: dict) -> None:
    runio.write_json_atomic(Path(folder) / STUDY, doc)


def write_replay(folder: Path, doc: dict) -> None:
    runio.write_json_atomic(Path(folder) / REPLAY, doc)
