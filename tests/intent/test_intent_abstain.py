"""The shipped model's abstain rule in eval rows: real procedural motions seen from a
drone, classified by the shipped 11-class checkpoint; one character it answers, one it
abstains on, one with some windows answered."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from rangebench.intent import load_classifier, sequence_intent

# (intent, motion seed) -> what the shipped model does with the 90-frame clip seen from
# 12 m altitude and 15 m ground range (191 px tall): windows answered of 4, votes
CASES = {("enthusiastic", 1): (4, "enthusiastic", "enthusiastic"),  # every window answered, right
         ("go away", 4): (0, None, "none"),  # every window under p_min: abstains (and was wrong)
         ("go away", 2): (2, "go away", "go away")}  # two windows under the rule, two answered


def _track(intent: str, seed: int):
    from rangebench.intent.data import fixed_view_track, motion_library_source

    kp = motion_library_source(intent, seed, 90, variety=True)
    xy, conf, _ = fixed_view_track(kp, altitude_m=12.0, ground_range_m=15.0)
    return xy, conf


@pytest.fixture(scope="module")
def shipped():
    return load_classifier(None)


def test_shipped_checkpoint_carries_its_rule(shipped):
    rule = shipped.meta["abstain"]
    # chosen on validation windows: c10 did not help there, so the rule is top probability only
    assert rule["p_min"] == pytest.approx(0.65) and rule["c10_min"] == pytest.approx(0.0)
    assert shipped.describe()["abstain"] == rule
    assert shipped.meta["logit_bias"] == {"none": pytest.approx(0.5)}


@pytest.mark.parametrize("case", list(CASES))
def test_sequence_intent_applies_the_rule_per_window(shipped, case):
    xy, conf = _track(*case)
    r = sequence_intent(shipped, xy, conf, np.ones(len(xy), bool))
    n_answered, answered_vote, all_vote = CASES[case]
    rule = shipped.meta["abstain"]
    # the rule, window by window, from the values the model gave
    expect = [p >= rule["p_min"] and c >= rule["c10_min"] for p, c in zip(r["window_pmax"], r["window_c10"])]
    assert r["window_answered"] == expect
    assert r["n_windows"] == 4 and sum(expect) == n_answered and r["n_abstained"] == 4 - n_answered
    assert r["intent_answered"] == answered_vote and r["intent"] == all_vote
    assert r["abstained"] is (n_answered == 0)


def test_eval_rows_abstain_and_the_summary_counts_it(shipped):
    from rangebench.evaluate.metrics import bin_table, intent_coverage_line
    from rangebench.intent.annotate import apply_intent

    rows, frames, dets = [], {}, {}
    for cid, (intent, seed) in enumerate(CASES):
        xy, conf = _track(intent, seed)
        for f in range(len(xy)):
            d = dets.setdefault(f, SimpleNamespace(kpt_xy_px=np.zeros((3, 17, 2)), kpt_conf=np.zeros((3, 17))))
            d.kpt_xy_px[cid], d.kpt_conf[cid] = xy[f], conf[f]
        frames[(0, cid)] = (list(range(len(xy))), [cid] * len(xy))
        rows.append({"sequence": 0, "character_id": cid, "source": "avatar", "intent": intent, "static": False,
                     "distance_m": 19.0, "detection_rate": 1.0, "visible_keypoints": 17.0, "n_frames": 90,
                     "oks": math.nan, "intent_pred": None, "intent_abstained": False, "c10": math.nan,
                     "n_intent_windows": 0})
    apply_intent(rows, shipped, sequence_intent, frames, dets)
    assert [r["intent_pred"] for r in rows] == ["enthusiastic", None, "go away"]
    assert [r["intent_abstained"] for r in rows] == [False, True, False]
    assert [r["intent_pred_all_windows"] for r in rows] == ["enthusiastic", "none", "go away"]
    assert [r["n_intent_windows_answered"] for r in rows] == [4, 0, 2]
    assert all(0.1 <= r["c10"] <= 1.0 for r in rows)  # c10 stays: the mean over every window

    table, summary = bin_table(rows, np.array([0.0, 30.0]), np.random.default_rng(0), n_boot=50)
    e = table[0]
    assert e["n_intent"] == 2 and e["n_intent_abstained"] == 1
    assert e["intent_accuracy"] == 1.0  # over the two answered characters
    assert e["intent_coverage"] == pytest.approx(2 / 3)
    assert e["intent_accuracy_all_windows"] == pytest.approx(2 / 3)  # the rule off: go away read wrong
    it = summary["series"]["avatar"]["intent"]
    assert (it["n_answered"], it["n_abstained"]) == (2, 1)
    assert it["coverage"] == pytest.approx(2 / 3) and it["accuracy_answered"] == 1.0
    assert intent_coverage_line(summary["series"], shipped.meta["abstain"]) == (
        "a character is not answered when all its windows have top p < 0.65: avatar 2 of 3 answered "
        "(coverage 0.67), accuracy 1.00 on those, 0.67 on all 3 with the rule off")


def test_terminal_intent_cell_and_lines():
    from rangebench.commands.eval_ import _intent_cell, _intent_lines

    assert _intent_cell({"intent_accuracy": 0.5, "n_intent": 2, "n_intent_abstained": 1}) == "0.50 (2/3)"
    assert _intent_cell({"intent_accuracy": math.nan, "n_intent": 0, "n_intent_abstained": 2}) == "— (0/2)"
    assert _intent_cell({"intent_accuracy": math.nan, "n_intent": 0, "n_intent_abstained": 0}) == "—"
    series = {"avatar": {"intent": {"n_answered": 0, "n_abstained": 1, "coverage": 0.0, "accuracy_answered": None,
                                    "accuracy_all_windows": 1.0}}}
    r = {"intent_classifier": {"caption": "cnn_lstm (...)", "abstain": {"p_min": 0.55, "c10_min": 0.5}},
         "summary": {"series": series}}
    assert _intent_lines(r) == [
        "intent classifier: cnn_lstm (...)",
        "intent: a character is not answered when all its windows have top p < 0.55 or c10 < 0.50: avatar 0 of 1 "
        "answered (coverage 0.00), 1.00 on all 1 with the rule off"]
    assert _intent_lines({"intent_classifier": None}) == []
