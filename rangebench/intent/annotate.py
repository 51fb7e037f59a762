"""Intent annotation of eval's per-character rows: each row's matched detections per
frame (a protocol's ``Scored.per_char``) become keypoint tracks that the classifier
(``rangebench.intent``) votes on, window by window; the row's intent columns
(``intent_pred``, ``intent_abstained``, ``intent_pred_all_windows``, ``c10``, window
counts) are filled in place. A static cutout (one photo) or a row without an intent
label is skipped and says why in ``intent_note``."""

from __future__ import annotations

import math

import numpy as np

from rangebench import progress
from rangebench.errors import RangebenchError
from rangebench.types import STATIC_NOTE


def annotate(rows: list[dict], per_char: dict[tuple[int, int], tuple[list[int], list]], dets_by_frame, *,
             enabled: bool = True, model: str | None = None, stride: int = 1,
             show_progress: bool = False) -> tuple[str, dict | None]:
    """Fill the rows' intent columns when a classifier is available (``model`` None: the
    shipped one); returns the note (``"ok"`` or why not) and what the outputs say about
    the classifier (None without one)."""
    clf, seq_intent, note = load_for_eval(enabled, model, stride)
    if clf is not None:
        apply_intent(rows, clf, seq_intent, per_char, dets_by_frame, show_progress)
    return note, describe(clf)


def load_for_eval(enabled: bool, model: str | None, stride: int):
    """(classifier, sequence_intent, note); classifier None when unavailable."""
    if not enabled:
        return None, None, "intent disabled (--no-intent)"
    if stride > 1:
        return None, None, f"intent needs every frame (60-frame windows); skipped at --stride {stride}"
    try:
        from rangebench.intent import load_classifier, sequence_intent
    except ImportError:
        return None, None, "no intent model (rangebench.intent not available)"
    try:
        return load_classifier(model), sequence_intent, "ok"
    except RangebenchError:
        if model:
            raise
        return None, None, "no intent model (no shipped checkpoint)"


def describe(clf) -> dict | None:
    """What ``metrics.json``, the figure and the table say about the intent classifier."""
    if clf is None:
        return None
    from rangebench.intent.classifier import classifier_caption

    d = clf.describe()
    return {**d, "caption": classifier_caption(d)}


def apply_intent(rows: list[dict], clf, seq_intent, series_frames: dict[tuple[int, int], tuple[list[int], list]],
                  dets_by_frame, show_progress: bool = False) -> None:
    """Fill the intent columns of each row (``fill_intent``) from its per-frame detections; a static
    cutout (one photo, no motion, no intent) is skipped and says so in ``intent_note``."""
    with progress.task("intent", len(rows), unit="characters", enabled=show_progress) as bar:
        for r in rows:
            bar.advance()
            row_intent(r, clf, seq_intent, series_frames, dets_by_frame)


def row_intent(r: dict, clf, seq_intent, series_frames, dets_by_frame) -> None:
    if r.get("static") or r.get("intent") is None:  # one photo: no motion, no intent
        r["intent_note"] = STATIC_NOTE if r.get("static") else "no intent label"
        return
    key = (r["sequence"], r["character_id"])
    if key in series_frames:
        fs, det_idx = series_frames[key]
        T = len(fs)
        xy, conf, present = np.zeros((T, 17, 2)), np.zeros((T, 17)), np.zeros(T, bool)
        for t, (f, j) in enumerate(zip(fs, det_idx)):
            if j is not None and j >= 0:
                d = dets_by_frame[f]
                xy[t], conf[t], present[t] = d.kpt_xy_px[j], d.kpt_conf[j], True
        fill_intent(r, seq_intent(clf, xy, conf, present))


def fill_intent(r: dict, res: dict) -> None:
    """A row's intent columns from ``sequence_intent``: ``intent_pred`` is the vote of the
    windows the classifier's abstain rule answers (None when it answers none of them:
    ``intent_abstained`` True); ``intent_pred_all_windows`` the vote of every window, as
    if the rule were off; ``c10`` the mean over every window."""
    r["intent_pred"] = res.get("intent_answered", res.get("intent"))
    r["intent_abstained"] = bool(res.get("abstained", False))
    r["intent_pred_all_windows"] = res.get("intent")
    r["c10"] = math.nan if res.get("c10") is None else float(res["c10"])
    r["n_intent_windows"] = int(res.get("n_windows", 0))
    r["n_intent_windows_answered"] = r["n_intent_windows"] - int(res.get("n_abstained", 0))
