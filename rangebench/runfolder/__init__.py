"""The run folder (``docs/run-folder.md``): its file names and every reader and writer of
its formats (camera.json with its geo reference, poses.npz, config.yaml, manifest.json,
ground_truth.json, placements.json, detections.json, tracks.json, metrics.csv/json,
eval_manifest.json, replay.json, a study's study.json). A procedural scene's footage folder shares the
camera.json and poses formats. Writes are atomic (``rangebench.runio``); a missing or
broken file is one ``RangebenchError`` line naming it.

``read``: ``load_run`` and the readers; ``write``: the writers; ``formats``: the row
formats (COCO results rows of detections.json, the metrics.csv table).
"""

from rangebench.runfolder.formats import METRICS_CSV_COLUMNS, from_coco_results, metrics_csv, to_coco_results
from rangebench.runfolder.groundtruth import GroundTruthSet, annotation_series, is_visible
from rangebench.runfolder.names import (
                                        CAMERA,
                                        CONFIG,
                                        DETECTIONS,
                                        EVAL_MANIFEST,
                                        GROUND_TRUTH,
                                        MANIFEST,
                                        MANIFEST_FORMAT,
                                        METRICS_CSV,
                                        METRICS_JSON,
                                        PLACEMENTS,
                                        POSES,
                                        REPLAY,
                                        SEGMENTS,
                                        STUDY,
                                        TRACKS,
)
from rangebench.runfolder.read import (
                                        Clip,
                                        RunFolder,
                                        check_videos,
                                        load_run,
                                        read_camera,
                                        read_detections,
                                        read_geo_ref,
                                        read_json,
                                        read_metrics_rows,
                                        read_poses,
)
from rangebench.runfolder.write import (
                                        write_camera,
                                        write_config,
                                        write_detections,
                                        write_eval_manifest,
                                        write_ground_truth,
                                        write_manifest,
                                        write_metrics,
                                        write_placements,
                                        write_poses,
                                        write_replay,
                                        write_study,
                                        write_tracks,
)

__all__ = [
    "CAMERA", "CONFIG", "DETECTIONS", "EVAL_MANIFEST", "GROUND_TRUTH", "MANIFEST", "MANIFEST_FORMAT",
    "METRICS_CSV", "METRICS_CSV_COLUMNS",
    "METRICS_JSON", "PLACEMENTS", "POSES", "REPLAY", "SEGMENTS", "STUDY", "TRACKS", "Clip", "GroundTruthSet",
    "RunFolder", "annotation_series", "check_videos",
    "from_coco_results", "is_visible", "load_run", "metrics_csv", "read_camera", "read_detections", "read_geo_ref",
    "read_json", "read_metrics_rows", "read_poses", "to_coco_results", "write_camera", "write_config",
    "write_detections", "write_eval_manifest", "write_ground_truth", "write_manifest", "write_metrics",
    "write_placements", "write_poses", "write_replay", "write_study", "write_tracks",
]
