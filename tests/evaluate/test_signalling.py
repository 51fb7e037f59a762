"""The rescue question: signallers read as signalling (signal detection rate) and
non-signallers read as signalling (false-signal rate), per bin and per series, with
character-level intervals; hand-built rows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rangebench.binning import parse_bins
from rangebench.evaluate import range_fit
from rangebench.evaluate.metrics import NO_NONE_NOTE, bin_table, signalling_columns, signalling_text


def _row(cid: int, dist: float, intent: str | None, pred: str | None, abstained: bool = False,
         source: str = "avatar") -> dict:
    return {"source": source, "sequence": 0, "character_id": cid, "distance_m": dist, "detection_rate": 1.0,
            "visible_keypoints": 12.0, "n_frames": 120, "n_matched": 120, "n_frames_kpts8": 120, "oks": 0.8,
            "pixel_height": 100.0, "intent": intent, "intent_pred": pred, "intent_abstained": abstained,
            "intent_pred_all_windows": pred, "c10": 0.9}


# near bin (0-20 m): 5 signallers read (3 answered with an intent, one "none", one abstained),
# one signaller never read (no window), 4 non-signallers read (2 answered as signalling), a
# static photo; far bin (20-60 m): 2 signallers (1 read as signalling), 1 non-signaller
NEAR = [_row(0, 10, "come to me", "come to me"), _row(1, 11, "dancing", "go away"),  # a wrong intent still signals
        _row(2, 12, "go away", "none"), _row(3, 13, "surprise", None, abstained=True),
        _row(4, 14, "laughing", "laughing"), _row(5, 15, "laughing", None),
        _row(6, 10, "none", "none"), _row(7, 11, "none", None, abstained=True),
        _row(8, 12, "none", "we have a deal"), _row(9, 13, "none", "dancing"), _row(10, 14, None, None)]
FAR = [_row(11, 30, "dancing", "dancing"), _row(12, 40, "go away", None, abstained=True),
       _row(13, 50, "none", "none")]


def test_signalling_counts_abstentions_as_misses_and_skips_unread_characters():
    w = np.ones((50, len(NEAR)))
    c = signalling_columns(NEAR, w)
    assert (c["n_signallers"], c["n_signal_detected"]) == (5, 3) and c["signal_detection_rate"] == pytest.approx(0.6)
    assert (c["n_nonsignallers"], c["n_false_signals"]) == (4, 2) and c["false_signal_rate"] == pytest.approx(0.5)
    assert c["few_signallers"] is False and c["few_nonsignallers"] is False
    # every resample the same: the interval is the Wilson interval of 3 of 5 (characters the trials)
    assert c["signal_detection_rate_ci"] == pytest.approx(list(range_fit.wilson_interval(0.6, 5)))
    assert c["false_signal_rate_ci"] == pytest.approx(list(range_fit.wilson_interval(0.5, 4)))
    far = signalling_columns(FAR, np.ones((50, 3)))
    assert far["n_signallers"] == 2 and far["signal_detection_rate"] == 0.5 and far["few_signallers"] is True
    assert all(math.isnan(v) for v in far["signal_detection_rate_ci"])
    assert far["n_nonsignallers"] == 1 and far["false_signal_rate"] == 0.0 and far["few_nonsignallers"] is True


def test_bins_and_summary_carry_both_rates_with_character_intervals():
    cut = [_row(20 + k, 10 + k, "dancing", "dancing" if k else None, abstained=not k, source="real cutout")
           for k in range(4)]
    table, summary = bin_table(NEAR + FAR + cut, parse_bins("0,20,60"), np.random.default_rng(0), n_boot=400)
    by = {(e["bin"], e["series"]): e for e in table}
    near, far = by[("0-20", "avatar")], by[("20-60", "avatar")]
    assert near["signal_detection_rate"] == pytest.approx(0.6) and near["false_signal_rate"] == pytest.approx(0.5)
    lo, hi = near["signal_detection_rate_ci"]
    w_lo, w_hi = range_fit.wilson_interval(0.6, 5)
    assert lo <= w_lo < 0.6 < w_hi <= hi <= 1.0  # at least the Wilson interval, resampled characters
    assert far["few_signallers"] and math.isnan(far["signal_detection_rate_ci"][0])
    av = summary["series"]["avatar"]["signalling"]
    assert (av["n_signallers"], av["n_signal_detected"], av["n_nonsignallers"], av["n_false_signals"]) == (7, 4, 5, 2)
    assert av["signal_detection_rate"] == pytest.approx(4 / 7) and av["false_signal_rate"] == pytest.approx(0.4)
    assert av["signal_note"] is None and av["false_signal_note"] is None
    assert av["false_signal_rate_ci"][0] < 0.4 < av["false_signal_rate_ci"][1]
    # a series without non-signallers: no false-signal rate, and why
    rc = summary["series"]["real cutout"]["signalling"]
    assert rc["signal_detection_rate"] == 0.75 and rc["n_nonsignallers"] == 0
    assert math.isnan(rc["false_signal_rate"]) and rc["false_signal_note"] == NO_NONE_NOTE
    assert by[("0-20", "real cutout")]["n_nonsignallers"] == 0
    det, false = signalling_text(rc)
    assert det.startswith("0.75 [") and det.endswith("(3/4)")
    assert false == "not measured (no `none` characters: run place --with-none)"
    one = signalling_columns(FAR[:1], np.ones((10, 1)))
    assert signalling_text(one)[0] == "1.00 (1/1; no interval: fewer than 3 characters)"


def test_none_characters_that_were_never_read_are_not_the_same_as_none_placed():
    rows = [_row(0, 10, "dancing", "dancing"), _row(1, 10, "none", None)]  # the none character has no window
    _, summary = bin_table(rows, parse_bins("0,20"), np.random.default_rng(0), n_boot=50)
    note = summary["series"]["avatar"]["signalling"]["false_signal_note"]
    assert note == "no `none` character was read (none had a 60-frame window)"
    unread = [_row(0, 10, "dancing", None), _row(1, 10, "none", None)]
    _, summary = bin_table(unread, parse_bins("0,20"), np.random.default_rng(0), n_boot=50)
    sig = summary["series"]["avatar"]["signalling"]
    assert sig["signal_note"] == sig["false_signal_note"] == "no intent readings (intent off, or no 60-frame window)"


def test_the_intent_panel_draws_both_rates_and_says_why_one_is_missing():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rangebench.detect.run_sweep import plain as _plain
    from rangebench.viz.figures import signalling_overlay

    cut = [_row(20 + k, 10 + k, "dancing", "dancing", source="real cutout") for k in range(3)]
    table, _ = bin_table(NEAR + FAR + cut, parse_bins("0,20,60"), np.random.default_rng(0), n_boot=100)
    fig, ax = plt.subplots()
    notes = signalling_overlay(ax, _plain(table), ["avatar", "real cutout"], np.arange(2), [-0.1, 0.1])
    lines = {(ln.get_gid(), ln.get_color()) for ln in ax.get_lines()}
    assert ("signal_detection", "tab:blue") in lines and ("false_signal", "tab:blue") in lines
    assert ("signal_detection", "tab:orange") in lines and ("false_signal", "tab:orange") not in lines
    assert notes == ["real cutout: no false-signal rate (no `none` characters: run place --with-none)"]
    sig = next(ln for ln in ax.get_lines() if ln.get_gid() == "signal_detection" and ln.get_color() == "tab:blue")
    assert list(sig.get_ydata()) == pytest.approx([0.6, 0.5])
    plt.close(fig)


def test_the_terminal_prints_both_rates_within_80_columns_and_why_one_is_missing():
    from rich.console import Console

    from rangebench.commands.eval_ import SIGNALLING_HEAD, signalling_lines, signalling_tables

    cut = [_row(20 + k, 10 + k, "dancing", "dancing", source="real cutout") for k in range(3)]
    table, summary = bin_table(NEAR + FAR + cut, parse_bins("0,20,60"), np.random.default_rng(0), n_boot=100)
    con = Console(width=80, record=True)
    con.print(SIGNALLING_HEAD, highlight=False, markup=False)
    tables = signalling_tables(table, summary["series"])
    for t in tables:
        con.print(t)
    for line in signalling_lines(summary["series"]):
        con.print(line, highlight=False, markup=False)
    text = con.export_text()
    assert max(len(ln) for ln in text.splitlines()) <= 80
    assert [len(t.columns) for t in tables] == [3, 2]  # real cutout: no non-signallers column
    assert " 0-20   0.60 [" in text and "] 3/5 " in text and "0.50 1/2*" in text and "0.00 0/1*" in text
    assert "  real cutout: false signals: no `none` characters: run place --with-none" in text
    assert "  avatar: non-signallers read as signalling 0.40 [" in text and "(2/5)" in text


def test_the_recording_summary_names_the_threshold_and_both_rescue_rates():
    from rangebench.evaluate.report import Report

    table, summary = bin_table(NEAR + FAR, parse_bins("0,20,60"), np.random.default_rng(0), n_boot=100)
    doc = {"run": "/runs/park_a", "protocol": "park", "model": "/m/far-pose.pt", "backend": "openvino", "conf": 0.5,
           "tile_px": 640, "overlap_px": 128, "imgsz": 640, "stride": 1, "stride_note": "every frame evaluated",
           "summary": summary}
    text = Report(doc=doc, rows=[], frames=[], dets={}, matches={}).summary_text
    det, false = signalling_text(summary["series"]["avatar"]["signalling"])
    assert "`far-pose.pt` (openvino, conf 0.5)" in text
    assert f"- avatar: signallers read as signalling {det}" in text
    assert f"- avatar: non-signallers read as signalling {false}" in text and "(2/5)" in false
