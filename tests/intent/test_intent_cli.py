"""The shipped intent checkpoint and the `rangebench intent` commands."""

from __future__ import annotations

import json

import pytest

from rangebench.types import CLASSES
from tests.helpers.cli import run_cli


def test_shipped_checkpoint_loads_with_metadata_and_beats_a_floor():
    from rangebench.intent import load_classifier
    from rangebench.intent.classifier import DEFAULT_CHECKPOINT
    from rangebench.intent.train import evaluate_classifier

    assert DEFAULT_CHECKPOINT.stat().st_size < 5e6  # a small file
    clf = load_classifier()
    assert clf.classes == CLASSES and clf.window == 60 and clf.horizon == 30 and clf.model_name == "cnn_lstm"
    # eleven classes with 'none', an abstain rule chosen on validation data, said where it comes from
    assert clf.classes[-1] == "none" and 0.0 <= clf.meta["abstain"]["p_min"] <= 1.0
    assert "validation" in clf.meta["abstain"]["chosen_on"]
    assert clf.describe()["includes_none"] and "real CMU motion capture" in clf.describe()["trained_on"]
    assert clf.meta["normalization"]["version"] == 1
    assert clf.meta["training"]["seed"] == 0 and clf.meta["versions"]["rangebench"]
    # fixed-seed held-out set (test-split motions, never seen in training), clean views
    # both keypoint definitions (FK and the anny body's regressor)
    r = evaluate_classifier(clf, seed=7, n_motions_per_class=4, views_per_motion=3, levels={"clean": 0.0})
    assert r["n_windows"] == 132 and r["keypoints"] == "mixed" and r["variety"] is True
    assert r["accuracy"] >= 0.6, r["accuracy"]  # chance is 1/11 (measured 0.70)
    assert r["macro_f1"] >= 0.6, r["macro_f1"]


def test_intent_eval_cli_json_and_pngs(tmp_path):
    out = tmp_path / "ev"
    p = run_cli("intent", "eval", "--seed", "3", "--n-motions", "2", "--views", "1", "--keypoints", "fk",
                "--out", out, "--json")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["model"] == "cnn_lstm" and r["seed"] == 3 and r["n_windows"] == 22 and r["keypoints"] == "fk"
    assert set(r["by_level"]) == {"clean", "mild", "detector", "heavy"}
    assert set(r["per_class_recall"]) == set(CLASSES)
    assert sum(map(sum, r["confusion"])) == 22
    assert "classes, incl. 'none'" in r["classifier"]["caption"] and set(r["none_rates"]) == set(r["by_level"])
    pts = r["risk_coverage"]["by_probability"]["points"]
    assert pts[-1]["coverage"] == 1.0 and pts[-1]["accuracy"] == pytest.approx(r["by_level"]["detector"]["accuracy"])
    assert 0.0 <= r["abstain"]["clean"]["coverage"] <= 1.0
    assert len(r["rollout"]["running_accuracy"]) == 10
    assert 0.0 <= r["rollout"]["selective"]["0.8"]["coverage"] <= 1.0
    png = out / "confusion_clean.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((out / "report.json").read_text())["accuracy"] == r["accuracy"]


def test_intent_eval_cli_bad_checkpoint_is_one_line(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_text("hello")
    p = run_cli("intent", "eval", bad, "--json")
    assert p.returncode == 1
    assert p.stdout == ""
    want = f"error: {bad}: not a readable intent checkpoint (expected a file written by rangebench intent train)"
    assert p.stderr.strip().splitlines() == [want]


def test_intent_train_cli_tiny(tmp_path):
    ck = tmp_path / "tiny.pt"
    p = run_cli("intent", "train", "--model", "mlp", "--epochs", "1", "--n-motions", "1", "--views", "3",
                "--eval-motions", "1", "--out", ck, "--json")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["checkpoint"] == str(ck) and ck.is_file() and r["model"] == "mlp"
    assert 0 < r["n_train_windows"] <= 33  # 11 classes x 1 motion x 3 views
    assert set(r["held_out"]["by_level"]) == {"clean", "mild", "detector", "heavy"}
    from rangebench.intent import load_classifier

    clf = load_classifier(ck)
    assert clf.model_name == "mlp" and clf.meta["training"]["train"]["epochs"] == 1
    p = run_cli("intent", "train", "--model", "resnet", "--json")
    assert p.returncode == 1 and "--model: expected one of cnn_lstm, lstm, transformer, mlp" in p.stderr
