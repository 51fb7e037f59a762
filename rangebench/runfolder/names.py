"""File names of a run folder (``docs/run-folder.md``)."""

CONFIG = "config.yaml"
MANIFEST = "manifest.json"
MANIFEST_FORMAT = 1  # manifest.json's format_version (absent in runs written before it: 1)
CAMERA = "camera.json"
POSES = "poses.npz"
PLACEMENTS = "placements.json"
GROUND_TRUTH = "ground_truth.json"
DETECTIONS = "detections.json"
TRACKS = "tracks.json"
METRICS_CSV = "metrics.csv"
METRICS_JSON = "metrics.json"
EVAL_MANIFEST = "eval_manifest.json"
REPLAY = "replay.json"
STUDY = "study.json"  # an adaptive range study's plan, steps and stopping reason (its own folder)
SEGMENTS = ".segments"  # an unfinished place run's finished sequences (removed when it completes)
