"""The golden Park and Resort runs (640x360, mannequin bodies, seed 0) and their checked-in
documents in ``tests/golden/<protocol>/``: ``ground_truth.json`` (place), the frozen
composite video(s) (``composite*.mp4``) with the ``detections.json`` the detector (OpenVINO
at f32) found in them, and ``metrics.json`` (eval of those frozen detections, so it guards
matching, tracking and binning whatever the detector does on the machine at hand). The
videos are frozen because a fresh place's pixels move with the CPU's BLAS kernels (seen:
OpenBLAS forced to Nehalem's kernels moved keypoints by up to 4 px from frame ~30 on, the
ground truth staying within +-0.05 px), so the end-to-end detector check runs on them. ``tests/test_golden.py`` compares fresh runs with them;
``scripts/record_goldens.py`` re-records them."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from rangebench import protocols
from tests.helpers.scenes import park_scene_yaml

GOLDEN_DIR = Path(__file__).resolve().parent.parent / "golden"
PROTOCOLS = ("park", "resort")
# keys of metrics.json that say how long, where or with what versions, not what was measured
VOLATILE = {"timings", "run", "outputs"}

GOLDEN_PARK = park_scene_yaml("goldenpark", seed=5, sequence_length=60, n_sequences=1, dfov_deg=40.0, n_trees=8,
                              altitude_m=6, pitch_deg=-18)

GOLDEN_RESORT = """
name: goldenresort
kind: procedural
camera: {width_px: 3840, height_px: 2160, dfov_deg: 40.0}
fps: 30
sequence_length: 120
allowed_classes: [plaza, sand, grass]
procedural:
  world: resort
  seed: 11
  extent_m: 200
  texel_m: 0.25
  n_trees: 0
  n_benches: 2
  building: false
  tree_belt: false
  flight:
    pattern: hover
    start_xy_m: [0, -42]
    heading_deg: 0
    speed_mps: 0.3
    altitude_m: [4.0, 4.0]
    gimbal_pitch_deg: [-16, -16]
    yaw_sweep_deg: 0
"""


def write_scenes(root: Path) -> None:
    """The two scene configs into ``root`` (footage goes where ``RANGEBENCH_FOOTAGE`` says)."""
    (root / "goldenpark.yaml").write_text(GOLDEN_PARK)
    (root / "goldenresort.yaml").write_text(GOLDEN_RESORT)


def place(root: Path, protocol: str) -> Path:
    """``run_place`` of the golden configuration into ``root/<protocol>``."""
    from rangebench.place import PlaceConfig
    from rangebench.place.run import run_place

    if protocol == "park":
        cfg = PlaceConfig(scene=str(root / "goldenpark.yaml"), seed=0, sequences=1, characters=5, cutouts=1,
                          body="mannequin", size=(640, 360))
    else:
        cfg = PlaceConfig(scene=str(root / "goldenresort.yaml"), seed=0, characters=1, cutouts=0, body="mannequin",
                          size=(640, 360), protocol_options={"resort": {"intents": 1, "seconds": 2.0}})
    run = root / protocol
    run_place(cfg, run, show_progress=False, protocol=protocols.for_scene)
    return run


def detector():
    """The detector the frozen detections come from and the end-to-end check runs: the
    default OpenVINO backend at f32 (OpenVINO's inference precision hint), which every
    x86 CPU runs; bf16 is what only some CPUs run."""
    from rangebench.detect import DetectorConfig

    return DetectorConfig(backend="openvino", precision="f32")


def evaluate(run: Path, detections: Path | None) -> dict:
    """Eval of ``run``: of the ``detections`` file when given (no detector runs), else a
    fresh sweep with ``detector()``. Returns metrics.json as written."""
    from rangebench.evaluate.pipeline import EvalOptions, run_eval

    run_eval(EvalOptions(run=run, bins="10m", detector=detector(), rerun=False, progress=False, n_boot=200,
                         reuse_detections=False, detections_file=detections), protocols.get)
    return json.loads((run / "metrics.json").read_text())


def normalised_metrics(doc: dict) -> dict:
    """metrics.json without what says how long, where or with which files: the volatile
    keys dropped, paths cut to file names."""
    out = {k: v for k, v in doc.items() if k not in VOLATILE}
    out["model"] = Path(out["model"]).name
    src = out.get("detections_source")
    if isinstance(src, dict) and "file" in src:
        out["detections_source"] = dict(src, file=Path(src["file"]).name)
    return out


def golden(protocol: str, name: str):
    """A checked-in golden document, parsed."""
    return json.loads((GOLDEN_DIR / protocol / name).read_text())


def golden_detections(protocol: str) -> Path:
    return GOLDEN_DIR / protocol / "detections.json"


def clip_files(run: Path) -> list[Path]:
    """The composite video file(s) of a run folder."""
    from rangebench.runfolder import load_run

    return [c.path for c in load_run(run).clips]


def with_frozen_videos(run: Path, protocol: str, dst: Path) -> Path:
    """A copy of ``run`` at ``dst`` whose composite videos are the frozen golden ones."""
    shutil.copytree(run, dst)
    for clip in clip_files(dst):
        shutil.copyfile(GOLDEN_DIR / protocol / clip.name, clip)
    return dst
