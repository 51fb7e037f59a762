"""Golden runs: a fixed small Park and Resort place + eval give byte-identical
``ground_truth.json`` and identical ``metrics.json`` (timings, paths and versions aside)
to the digests recorded here. A refactor must not move them; a change that legitimately
alters a result updates the digest and says why in its commit message.

Recorded on the code of 2026-12-17 (before the protocols/replay/run-folder restructuring);
re-recorded by issue 15: the Park run's cutout is now a real-person cutout (the default
--cutout-source real) and every annotation and row carries series / view-elevation fields.
"""

from __future__ import annotations

import hashlib
import json
import math

import pytest

GOLDEN_PARK = """
name: goldenpark
kind: procedural
camera: {width_px: 3840, height_px: 2160, dfov_deg: 40.0}
fps: 30
sequence_length: 60
n_sequences: 1
allowed_classes: [grass, path, plaza, roof]
procedural:
  world: park
  seed: 5
  extent_m: 200
  texel_m: 0.25
  n_trees: 8
  n_benches: 2
  tree_belt: false
  flight:
    pattern: transect
    start_xy_m: [0, -20]
    heading_deg: 0
    speed_mps: 2.0
    altitude_m: [6, 6]
    gimbal_pitch_deg: [-18, -18]
    yaw_sweep_deg: 0
"""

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

# keys of metrics.json that say how long, where or with what versions, not what was measured
VOLATILE = {"timings", "run", "outputs"}

DIGESTS = {
    "park": {"ground_truth": "c9dd12a233ed9c113c0a97d2d31de6752f6c402a86a4d40a8c67f3f39f94e334",
             "metrics": "ad0de760eedb653fb28b7fb2bd94fe9ec13e11661dc7f09f3dbfb1e7fbb1abb4"},
    "resort": {"ground_truth": "118f7750877cab2890b31e7ad175833d4e1a01cb7526ec3b319cc52b9473115c",
               "metrics": "f2d6bd7affb7fdf688222b1ff9eb30196db10b365fe920696ec2ee628bdc224c"},
}


def _canonical(obj):
    """Floats to 9 significant digits (JSON round trips exactly, but be explicit), NaN as a
    string, dict keys sorted by json.dumps."""
    if isinstance(obj, float):
        return "nan" if math.isnan(obj) else float(f"{obj:.9g}")
    if isinstance(obj, dict):
        return {k: _canonical(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_canonical(v) for v in obj]
    return obj


def metrics_digest(path) -> str:
    """sha256 of metrics.json without its volatile keys, canonically serialised."""
    doc = json.loads(path.read_text())
    doc = {k: v for k, v in doc.items() if k not in VOLATILE}
    doc["model"] = doc["model"].rsplit("/", 1)[-1]  # the file, not where it is installed
    return hashlib.sha256(json.dumps(_canonical(doc), sort_keys=True).encode()).hexdigest()


def file_digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def golden_env(tmp_path_factory):
    root = tmp_path_factory.mktemp("golden")
    (root / "goldenpark.yaml").write_text(GOLDEN_PARK)
    (root / "goldenresort.yaml").write_text(GOLDEN_RESORT)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RANGEBENCH_FOOTAGE", str(root / "footage"))
        yield root


def _place_and_eval(root, protocol: str):
    from rangebench.detect import DetectorConfig
    from rangebench.evaluate.pipeline import EvalOptions, run_eval
    from rangebench.place import PlaceConfig
    from rangebench.place.run import run_place

    if protocol == "park":
        cfg = PlaceConfig(scene=str(root / "goldenpark.yaml"), seed=0, sequences=1, characters=5, cutouts=1,
                          body="mannequin", size=(640, 360))
    else:
        cfg = PlaceConfig(scene=str(root / "goldenresort.yaml"), seed=0, characters=1, cutouts=0, body="mannequin",
                          size=(640, 360), resort_intents=1, resort_seconds=2.0)
    run = root / protocol
    run_place(cfg, run, show_progress=False)
    # torch on one thread: OpenVINO's bf16 kernels on this CPU give keypoint confidences that
    # move in the third decimal with the process's threading state (seen: after other tests)
    det = DetectorConfig(backend="torch", threads=1)
    run_eval(EvalOptions(run=run, bins="10m", detector=det, rerun=False, progress=False, n_boot=200))
    return run


@pytest.mark.parametrize("protocol", ["park", "resort"])
def test_golden_run_is_unchanged(golden_env, protocol):
    run = _place_and_eval(golden_env, protocol)
    got = {"ground_truth": file_digest(run / "ground_truth.json"), "metrics": metrics_digest(run / "metrics.json")}
    m = json.loads((run / "metrics.json").read_text())
    # the run measures something: people found, keypoints and intent read (so the digest guards real
    # values; the resort subject's windows all fall under the shipped model's abstain rule)
    assert m["n_detections"] > 0 and any(r["n_matched"] > 0 and r.get("intent_pred_all_windows") for r in m["rows"])
    assert got == DIGESTS[protocol]
