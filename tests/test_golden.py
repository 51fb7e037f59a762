"""Golden runs: a fixed small Park and Resort place + eval (640x360, 60 frames, mannequin,
seed 0; ``tests/helpers/golden_runs.py``) compared field by field with the documents checked in
under ``tests/golden/<protocol>/``, each field within the tolerance its name gives it
(``tests/helpers/golden_compare.py``: ids and counts exact, pixels +-0.05 px, distances +-1e-3 m,
scores +-0.02, rates +-1/n, D50 within its interval). A failure names each field's JSON
path, both values and the tolerance.

- ``ground_truth.json`` of place against the golden one;
- ``metrics.json`` of eval run on the frozen ``detections.json`` (no detector runs), so it
  guards matching, tracking and binning whatever the detector does on this CPU;
- the detector end to end (OpenVINO at f32) on the frozen composite video against the
  frozen detections, matched by IoU.

Re-record (and see what moved): ``.venv/bin/python scripts/record_goldens.py``.
"""

from __future__ import annotations

import json

import pytest

from rangebench import protocols
from tests.helpers import golden_runs as G
from tests.helpers.golden_compare import compare, compare_detections, report


@pytest.fixture(scope="module")
def placed(tmp_path_factory):
    """protocol -> its placed run folder (placed once per module)."""
    root = tmp_path_factory.mktemp("golden")
    G.write_scenes(root)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RANGEBENCH_FOOTAGE", str(root / "footage"))
        runs: dict = {}

        def get(protocol: str):
            if protocol not in runs:
                runs[protocol] = G.place(root, protocol)
            return runs[protocol]

        yield get


@pytest.mark.parametrize("protocol", G.PROTOCOLS)
def test_golden_ground_truth(placed, protocol):
    run = placed(protocol)
    got = json.loads((run / "ground_truth.json").read_text())
    moved = compare(G.golden(protocol, "ground_truth.json"), got)
    assert not moved, report(moved, f"{protocol}/ground_truth.json")


@pytest.mark.parametrize("protocol", G.PROTOCOLS)
def test_golden_metrics_from_frozen_detections(placed, protocol):
    run = placed(protocol)
    m = G.evaluate(run, G.golden_detections(protocol))
    # the run measures something: people found, keypoints and intent read (the resort
    # subject's windows all fall under the shipped model's abstain rule)
    assert m["n_detections"] > 0 and any(r["n_matched"] > 0 and r.get("intent_pred_all_windows") for r in m["rows"])
    assert m["detections_source"]["kind"] == "file" and m["backend"] == "given"
    moved = compare(G.golden(protocol, "metrics.json"), G.normalised_metrics(m))
    assert not moved, report(moved, f"{protocol}/metrics.json")


@pytest.mark.parametrize("protocol", G.PROTOCOLS)
def test_detector_end_to_end_within_tolerance(placed, protocol, tmp_path):
    """The detector (OpenVINO, f32 precision hint) on this machine, run on the frozen
    composite video, finds what the frozen detections hold: boxes matched at IoU >= 0.5 overlap at >= 0.9, scores within 0.02,
    sure keypoints within 2 px, at most 2 detections away from the score threshold
    unmatched. (Measured here on the golden frames: torch f32 against the frozen OpenVINO
    f32 detections is within all of these.)"""
    run = G.with_frozen_videos(placed(protocol), protocol, tmp_path / protocol)
    m = G.evaluate(run, None)
    assert m["precision"] == "f32" and m["detections_source"] == {"kind": "sweep"}
    got = json.loads((run / "detections.json").read_text())
    frozen = json.loads(G.golden_detections(protocol).read_text())
    problems = compare_detections(frozen, got)
    assert not problems, "\n".join([f"{protocol}: detector vs frozen detections, {len(problems)} problem(s):"]
                                   + problems[:20] + ["(if intended: .venv/bin/python scripts/record_goldens.py --resweep)"])
    assert abs(len(got) - len(frozen)) <= 2


def test_comparator_names_field_values_and_tolerance():
    """The comparator on literal documents: what passes, what fails and what it says."""
    golden = {"n_frames": 60, "detection_rate": 0.5, "distance_m": 20.0, "bbox": [10.0, 20.0, 5.0, 8.0],
              "series": "avatar", "drop_below_range_m": 22.5, "drop_below_range_ci_m": [22.0, 23.0],
              "oks": 0.8, "keypoints": [1.0, 2.0, 2], "threshold": 0.5}
    same = dict(golden, detection_rate=0.5 + 1 / 61, distance_m=20.0009, bbox=[10.04, 20.0, 5.0, 8.0],
                drop_below_range_m=22.9, oks=0.815, keypoints=[1.04, 2.0, 2])
    assert compare(golden, same) == []
    bad = dict(golden, detection_rate=0.5 + 1.5 / 60, distance_m=20.002, bbox=[10.06, 20.0, 5.0, 8.0],
               series="real", drop_below_range_m=23.5, oks=0.83, keypoints=[1.0, 2.0, 1], threshold=0.502,
               n_frames=59, d90_m=40.0)
    moved = {m.path: m for m in compare(golden, bad)}
    assert set(moved) == {"$.detection_rate", "$.distance_m", "$.bbox[0]", "$.series", "$.drop_below_range_m",
                          "$.oks", "$.keypoints[2]", "$.threshold", "$.n_frames", "$.d90_m"}
    assert str(moved["$.distance_m"]) == "$.distance_m: golden 20.0, got 20.002 (+-0.001 m)"
    assert "+-1/n_frames = +-1/60" in moved["$.detection_rate"].tolerance
    assert "within the golden interval [22.000, 23.000] m" in moved["$.drop_below_range_m"].tolerance
    assert "re-record with .venv/bin/python scripts/record_goldens.py" in moved["$.d90_m"].tolerance
    assert compare({"a": [1, 2]}, {"a": [1]})[0].path == "$.a[len]"
    text = report(list(moved.values()), "x/metrics.json", limit=3)
    assert text.startswith("x/metrics.json: 10 field(s) differ") and "... and 7 more" in text


def test_detections_file_errors_are_one_line(placed, tmp_path):
    from rangebench.errors import RangebenchError
    from rangebench.evaluate.pipeline import EvalOptions, run_eval

    with pytest.raises(RangebenchError, match="none.json: detections file not found"):
        EvalOptions(run=placed("park"), detections_file=tmp_path / "none.json")
    rows = json.loads(G.golden_detections("park").read_text())
    bad = tmp_path / "detections.json"
    bad.write_text(json.dumps(rows[:3] + [dict(rows[0], image_id=999)]))
    with pytest.raises(RangebenchError, match="holds detections of frame 999, but the run has 60 frames"):
        run_eval(EvalOptions(run=placed("park"), detections_file=bad, rerun=False, progress=False, n_boot=10), protocols.get)
