"""`rangebench study`: sequences placed and evaluated one after another, each next one
aimed at the ranges the pooled fit leaves uncertain, stopped by target or count."""

from __future__ import annotations

import json

import pytest

from rangebench.errors import RangebenchError
from rangebench.study import MIN_WINDOW_M, next_window
from tests.helpers.cli import run_cli
from tests.helpers.golden_runs import GOLDEN_PARK

# the golden Park scene with 30-frame sequences: a study step is one short sequence
SMALL_PARK = GOLDEN_PARK.replace("name: goldenpark", "name: studypark").replace("sequence_length: 60",
                                                                                 "sequence_length: 30")
assert "sequence_length: 30" in SMALL_PARK


def test_next_window_aims_between_the_d90_and_d50_intervals():
    est = {"d50_m": 55.0, "d50_ci_m": [46.0, 61.0], "d90_m": 44.0, "d90_ci_m": [38.0, 47.0]}
    assert next_window(est, [], "avatar") == [26.5, 72.5]  # 38-61 m widened by half its span each side
    narrow = {"d50_m": 55.0, "d50_ci_m": [54.0, 56.0], "d90_m": 53.0, "d90_ci_m": [52.0, 54.0]}
    lo, hi = next_window(narrow, [], "avatar")
    assert hi - lo == pytest.approx(MIN_WINDOW_M) and lo < 52.0 and hi > 56.0
    rows = [{"source": "avatar", "distance_m": 57.1}, {"source": "avatar", "distance_m": 183.1}]
    unplaced = {"d50_m": None, "d50_ci_m": [None, None], "d90_ci_m": [None, None], "d50_bracket_m": [57.1, 183.1]}
    assert next_window(unplaced, rows, "avatar") == [0.0, 246.1]
    beyond = {"d50_m": None, "d50_ci_m": [None, None], "d90_ci_m": [None, None], "d50_bracket_m": [80.0, None]}
    assert next_window(beyond, rows, "avatar")[1] > 183.1  # look further than anyone was


def test_study_places_the_second_sequence_where_the_first_left_doubt(tmp_path, monkeypatch):
    from rangebench.detect import DetectorConfig
    from rangebench.place import PlaceConfig
    from rangebench.study import StudyOptions, run_study

    monkeypatch.setenv("RANGEBENCH_FOOTAGE", str(tmp_path / "footage"))
    scene = tmp_path / "studypark.yaml"
    scene.write_text(SMALL_PARK)
    place = PlaceConfig(scene=str(scene), seed=0, characters=6, cutouts=0, body="mannequin", size=(1280, 720))
    opts = StudyOptions(out=tmp_path / "study", place=place, target_ci_m=0.01, max_sequences=2, stride=3,
                        n_boot=200, detector=DetectorConfig(precision="f32"), progress=False)
    doc = run_study(opts)
    assert doc["n_sequences"] == 2 and "max_sequences (2) reached" in doc["stop_reason"]
    first, second = doc["steps"]
    assert first["placed_range_m"] is None and second["placed_range_m"] == next_window(first, doc["rows"][:6], "avatar")
    lo, hi = second["placed_range_m"]
    placed2 = [r["distance_m"] for r in doc["rows"] if r["study_step"] == 1]
    # the placement bins are on the mean range over the sequence; a row's mean over its visible frames stays near it
    assert placed2 and all(lo - 2.0 <= d <= hi + 2.0 for d in placed2)
    assert second["n_characters_pooled"] == len(doc["rows"]) == first["n_characters"] + second["n_characters"]
    saved = json.loads((tmp_path / "study" / "study.json").read_text())
    assert saved["steps"][1]["placed_range_m"] == [lo, hi] and saved["plan"]["place"]["body"] == "mannequin"
    assert (tmp_path / "study" / "step_01" / "metrics.json").exists()
    with pytest.raises(RangebenchError, match="exists and is not empty"):
        run_study(opts)


def test_study_cli_bad_input_is_one_line(tmp_path):
    r = run_cli("study", "--out", tmp_path / "s", "--target-ci-m", "0")
    assert r.returncode == 1 and r.stderr == "error: --target-ci-m: expected > 0 m, got 0.0\n"
    r = run_cli("place", "--range-m", "80,40", "--out", tmp_path / "p")
    assert r.returncode == 1 and "--range-m: expected 0 <= lo < hi metres, got 80,40" in r.stderr
    r = run_cli("place", "--range-m", "far", "--out", tmp_path / "p")
    assert r.returncode == 1 and "--range-m: expected LO,HI" in r.stderr
