"""Intent of one character over one sequence from its detected keypoints."""

from __future__ import annotations

import numpy as np

from rangebench.intent import normalize as nz
from rangebench.intent.classifier import ROLLOUT_STEPS, IntentClassifier, abstain_mask, c10_score


def track_windows(kpt_xy_px, kpt_conf, present, *, window: int = 60, stride: int = 10,
                  min_present: float = 0.6) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Gap-filled sliding windows of one track.

    ``kpt_xy_px`` (T, 17, 2), ``kpt_conf`` (T, 17), ``present`` (T,) bool. Short gaps are
    interpolated (``normalize.fill_gaps``); a window is kept when at least
    ``min_present`` of its frames hold the person (detected or interpolated: any valid
    keypoint). Returns xy (n, window, 17, 2), conf (n, window, 17) and the window start
    frames.
    """
    xy = np.asarray(kpt_xy_px, dtype=np.float64)
    conf = np.asarray(kpt_conf, dtype=np.float64)
    pres = np.asarray(present, dtype=bool)
    T = xy.shape[0] if xy.ndim == 3 else -1
    if xy.shape != (T, 17, 2) or conf.shape != (T, 17) or pres.shape != (T,):
        raise ValueError(f"expected kpt_xy_px (T, 17, 2), kpt_conf (T, 17), present (T,); "
                         f"got {xy.shape}, {conf.shape}, {pres.shape}")
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    xy, conf = nz.fill_gaps(xy, conf, pres)
    frame_ok = (conf >= nz.CONF_THRESHOLD).any(axis=1)
    starts = [s for s in range(0, T - window + 1, stride) if frame_ok[s:s + window].mean() >= min_present]
    if not starts:
        return np.zeros((0, window, 17, 2)), np.zeros((0, window, 17)), []
    idx = np.asarray(starts)[:, None] + np.arange(window)[None]
    return xy[idx], conf[idx], starts


def sequence_intent(clf: IntentClassifier, kpt_xy_px, kpt_conf, present, *, stride: int = 10,
                    min_present: float = 0.6) -> dict:
    """Majority-vote intent of one character's track over a sequence, with c10 and the
    classifier's abstain rule.

    ``kpt_xy_px`` (T, 17, 2) px, ``kpt_conf`` (T, 17), ``present`` (T,) bool: the
    character's matched (Park) or tracked (Resort) detections, frame by frame (any
    values where ``present`` is False). Sliding ``clf.window``-frame windows every
    ``stride`` frames; gaps of <= 5 frames are interpolated and the rest masked; windows
    with fewer than ``min_present`` frames holding the person are dropped. Each kept
    window is classified and rolled out autoregressively for 10 steps; its c10 is the
    self-consistency of those 10 predictions.

    Returns ``intent`` (majority vote over all windows' first predictions; ties go to the
    highest mean probability; None without a window), ``c10`` (mean of the windows' c10;
    None without a window or for a classifier without a forecast, which has no rollout),
    ``n_windows``, ``window_intents``, ``window_starts``, ``window_c10``, ``probs`` (mean
    class probabilities over windows, or None), ``window_pmax`` (top probability per
    window), and the abstain rule's verdict (``clf.meta["abstain"]``, ``{p_min, c10_min}``;
    a classifier without one answers every window): ``window_answered`` (per window),
    ``n_abstained`` (windows not answered), ``intent_answered`` (the majority vote over the
    answered windows only; None when none is) and ``abstained`` (True when there are
    windows and the rule answers none of them).
    """
    xy, conf, starts = track_windows(kpt_xy_px, kpt_conf, present, window=clf.window, stride=stride,
                                     min_present=min_present)
    if not starts:
        return {"intent": None, "c10": None, "n_windows": 0, "window_intents": [], "window_starts": [],
                "window_c10": [], "probs": None, "window_pmax": [], "window_answered": [], "n_abstained": 0,
                "intent_answered": None, "abstained": False}
    preds, probs = clf.rollout(xy, conf, steps=ROLLOUT_STEPS)  # (n, 10), (n, 10, K)
    first, p0 = preds[:, 0], probs[:, 0]
    forecast = getattr(clf, "has_forecast", True)
    window_c10 = [c10_score(row) for row in preds] if forecast else []
    pmax = p0.max(axis=1)
    answered = _answered(clf, pmax, window_c10 if forecast else np.ones(len(first)))
    winner = _vote(first, p0, len(clf.classes))
    kept = _vote(first[answered], p0[answered], len(clf.classes)) if answered.any() else None
    return {"intent": clf.classes[winner], "c10": float(np.mean(window_c10)) if forecast else None,
            "n_windows": len(starts), "window_intents": [clf.classes[i] for i in first], "window_starts": starts,
            "window_c10": window_c10, "probs": p0.mean(axis=0).tolist(), "window_pmax": pmax.tolist(),
            "window_answered": answered.tolist(), "n_abstained": int((~answered).sum()),
            "intent_answered": None if kept is None else clf.classes[kept], "abstained": kept is None}


def _vote(first: np.ndarray, p0: np.ndarray, n_classes: int) -> int:
    """Majority class of the windows' first predictions; ties go to the highest mean probability."""
    votes = np.bincount(first, minlength=n_classes)
    tied = np.flatnonzero(votes == votes.max())
    return int(tied[np.argmax(p0.mean(axis=0)[tied])])


def _answered(clf, pmax: np.ndarray, c10) -> np.ndarray:
    """(n,) bool: the windows the classifier's abstain rule answers (all without a rule)."""
    rule = (getattr(clf, "meta", None) or {}).get("abstain")
    if not rule:
        return np.ones(len(pmax), bool)
    return ~abstain_mask(pmax, c10, rule)
