"""Per-character (per sequence) metrics and the binned table.

Rows are plain dicts (one per character per sequence) so that they go straight into
``metrics.json`` / ``metrics.csv``; NaN means "not defined" (e.g. visible keypoints of
a character that was never matched) and becomes null in JSON.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from rangebench.binning import assign_bins, bin_label, first_crossing
from rangebench.evaluate import range_fit
from rangebench.evaluate.matching import KPT_RANGE_MIN, match_frames, nanmean  # noqa: F401  (re-exported)
from rangebench.protocols.base import FrameMatch  # noqa: F401  (the contract's type, re-exported)
from rangebench.runfolder import GroundTruthSet, annotation_series, is_visible  # noqa: F401  (the ground truth's owner)
from rangebench.types import INTENTS, NONE_INTENT

C10_CONFIDENT = 0.8  # c10 threshold for the "confident" accuracy/coverage columns
SERIES_ORDER = ("avatar", "real cutout", "rendered cutout", "cutout", "real")
# view elevation bins (deg above the horizontal, seen from the person) for the perspective split
ELEVATION_BINS_DEG = ((0.0, 20.0), (20.0, 40.0), (40.0, 90.01))
MIN_CHARACTERS_FOR_CI = 3  # a bin with fewer gets no interval and is flagged (few_characters)
RANGE_LEVELS = {"d50": 0.5, "d90": 0.9}
KPT_LEVEL = 0.5  # range where half of the visible frames still give >= KPT_RANGE_MIN keypoints
INTENT_LEVEL = 0.5  # range where intent accuracy over answered characters falls below this


def elevation_split(rows: list[dict], edges: np.ndarray, rng: np.random.Generator, n_boot: int = 1000,
                    threshold: float = 0.5) -> list[dict]:
    """The binned table again for each view-elevation bin (``ELEVATION_BINS_DEG``, by a
    row's mean ``view_elevation_deg``), every series in it: a real cutout is a photo
    taken from about eye level, so comparing it with the avatars (rendered from the
    drone's real viewpoint) at each elevation shows whether that perspective error
    matters. ``[{"elevation", "lo_deg", "hi_deg", "n_rows", "bins", "series"}]``."""
    out = []
    for lo, hi in ELEVATION_BINS_DEG:
        sel = [r for r in rows if lo <= r.get("view_elevation_deg", math.nan) < hi]
        label = f"< {hi:.0f} deg" if lo == 0 else (f"> {lo:.0f} deg" if hi > 90 else f"{lo:.0f}-{hi:.0f} deg")
        table, summary = bin_table(sel, edges, rng, n_boot, threshold=threshold) if sel else ([], {"series": {}})
        out.append({"elevation": label, "lo_deg": lo, "hi_deg": min(hi, 90.0), "n_rows": len(sel),
                    "bins": [e for e in table if e["n_characters"]], "series": summary["series"]})
    return out


def _series_of(rows: list[dict]) -> list[str]:
    present = {r["source"] for r in rows}
    return [s for s in SERIES_ORDER if s in present] + sorted(present - set(SERIES_ORDER))


def intent_columns(sel: list[dict], weights: np.ndarray) -> dict:
    """The intent columns of one bin's rows. ``intent_accuracy`` (with an interval from the
    character resamples ``weights`` (B, len(sel))), ``c10_mean`` and the c10 >= 0.8
    columns are over the answered rows (``intent_pred`` set); ``n_intent_abstained`` counts the rows the classifier's abstain
    rule left unanswered, ``intent_coverage`` = answered / (answered + abstained) and
    ``intent_accuracy_all_windows`` is the accuracy of the same rows with the rule off."""
    answered = [i for i, r in enumerate(sel) if r.get("intent_pred") is not None]
    ip = [(sel[i]["intent_pred"], sel[i]["intent"], sel[i]["c10"]) for i in answered]
    correct = np.array([p == t for p, t, _ in ip], float)
    c10 = np.array([c for _, _, c in ip], float)
    conf = np.isfinite(c10) & (c10 >= C10_CONFIDENT)
    n_ab = sum(1 for r in sel if r.get("intent_abstained"))
    forced = [r["intent_pred_all_windows"] == r["intent"] for r in sel if r.get("intent_pred_all_windows")]
    return {"intent_accuracy": nanmean(correct),
            "intent_accuracy_ci": _cluster_ci(correct, weights[:, answered], len(ip) < MIN_CHARACTERS_FOR_CI,
                                              proportion=True),
            "n_intent": len(ip), "n_intent_abstained": n_ab,
            "intent_coverage": len(ip) / (len(ip) + n_ab) if ip or n_ab else math.nan,
            "intent_accuracy_all_windows": nanmean(np.array(forced, float)),
            "c10_mean": nanmean(c10),
            "acc_at_c10_0.8": nanmean(correct[conf]) if len(ip) else math.nan,
            "coverage_c10_0.8": float(conf.mean()) if len(ip) else math.nan}


NO_NONE_NOTE = "no `none` characters: run place --with-none"


def _read(r: dict) -> bool:
    """The intent classifier read this row: it answered it, or its abstain rule declined."""
    return r.get("intent_pred") is not None or bool(r.get("intent_abstained"))


def _signals(r: dict) -> float:
    """1.0 when the row was answered with an intent other than ``none``, else 0.0."""
    return float(r.get("intent_pred") is not None and r["intent_pred"] != NONE_INTENT)


def signalling_columns(sel: list[dict], weights: np.ndarray, few_min: int = MIN_CHARACTERS_FOR_CI) -> dict:
    """The rescue question over ``sel`` (intervals from the character resamples ``weights``
    (B, len(sel)), widened to the Wilson interval; none below ``few_min`` characters).

    ``signal_detection_rate``: of the signallers the classifier read (true intent one of
    the ten, answered or abstained), the share answered with any intent but ``none`` (an
    abstention is a miss). ``false_signal_rate``: of the non-signallers it read (true
    intent ``none``, from ``place --with-none``), the share answered with a signalling
    intent (an abstention is no false signal). Characters with no 60-frame window are
    not read and count in neither. ``few_signallers`` / ``few_nonsignallers`` flag
    1-2 characters (no interval)."""
    out = {}
    for name, n_key, hit_key, truth in (("signal_detection_rate", "n_signallers", "n_signal_detected",
                                         lambda t: t in INTENTS),
                                        ("false_signal_rate", "n_nonsignallers", "n_false_signals",
                                         lambda t: t == NONE_INTENT)):
        member = [_read(r) and truth(r.get("intent")) for r in sel]
        v = np.array([_signals(r) if m else math.nan for r, m in zip(sel, member)], float)
        n = int(sum(member))
        few = n < few_min
        out.update({n_key: n, hit_key: int(np.nansum(v)) if n else 0,
                    name: nanmean(v), f"{name}_ci": _cluster_ci(v, weights, few, proportion=True),
                    f"few_{n_key[2:]}": 0 < n < few_min})
    return out


def signalling_summary(srows: list[dict], weights: np.ndarray) -> dict:
    """``signalling_columns`` over a whole series, with ``signal_note`` /
    ``false_signal_note`` saying why a rate is not measured (None when it is)."""
    out = signalling_columns(srows, weights)
    for key, n_key, truth, what in (("signal_note", "n_signallers", lambda t: t in INTENTS, "signalling"),
                                    ("false_signal_note", "n_nonsignallers", lambda t: t == NONE_INTENT, "`none`")):
        note = None
        if not out[n_key] and not any(truth(r.get("intent")) for r in srows):
            note = NO_NONE_NOTE if what == "`none`" else "no signalling characters"
        elif not out[n_key]:
            note = (f"no {what} character was read (none had a 60-frame window)" if any(_read(r) for r in srows)
                    else "no intent readings (intent off, or no 60-frame window)")
        out[key] = note
    return out


def signalling_text(sig: dict, digits: int = 2) -> tuple[str, str]:
    """(signal detection, false signal) as ``"0.64 [0.55, 0.72] (85/132)"`` (1-2 characters:
    no interval, and it says so); a rate that is not measured gives its note."""
    def one(rate, n, k, note):
        v, ci = sig.get(rate), sig.get(f"{rate}_ci") or [None, None]
        if not sig.get(n):
            return f"not measured ({sig.get(note) or 'no characters read'})"
        if ci[0] is None or not math.isfinite(ci[0]):
            return f"{v:.{digits}f} ({sig[k]}/{sig[n]}; no interval: fewer than {MIN_CHARACTERS_FOR_CI} characters)"
        return f"{v:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}] ({sig[k]}/{sig[n]})"
    return (one("signal_detection_rate", "n_signallers", "n_signal_detected", "signal_note"),
            one("false_signal_rate", "n_nonsignallers", "n_false_signals", "false_signal_note"))


def signalling_lines(series: dict) -> list[str]:
    """Per series read by the intent classifier, the two rescue numbers over all its bins."""
    lines = []
    for s, v in series.items():
        sig = v.get("signalling") or {}
        if not (sig.get("n_signallers") or sig.get("n_nonsignallers")):
            continue
        det, false = signalling_text(sig)
        lines.append(f"  {s}: signallers read as signalling {det}")
        lines.append(f"  {s}: false signals: {sig['false_signal_note']}" if not sig.get("n_nonsignallers") else
                     f"  {s}: non-signallers read as signalling {false}")
    return ["Read as signalling, all distances (95% intervals, characters resampled):"] + lines if lines else []


def intent_summary(rows: list[dict]) -> dict:
    """Intent over all of a series' rows: ``n_answered`` and ``accuracy_answered`` (rows
    the classifier answered), ``n_abstained``, ``coverage`` = answered / (answered +
    abstained), and ``accuracy_all_windows`` (the same rows, abstain rule off)."""
    ans = [r["intent_pred"] == r["intent"] for r in rows if r.get("intent_pred") is not None]
    n_ab = sum(1 for r in rows if r.get("intent_abstained"))
    forced = [r["intent_pred_all_windows"] == r["intent"] for r in rows if r.get("intent_pred_all_windows")]
    return {"n_answered": len(ans), "n_abstained": n_ab,
            "coverage": len(ans) / (len(ans) + n_ab) if ans or n_ab else math.nan,
            "accuracy_answered": nanmean(np.array(ans, float)),
            "accuracy_all_windows": nanmean(np.array(forced, float))}


def intent_coverage_line(series_summary: dict, rule: dict | None) -> str | None:
    """One line on how many characters the classifier answered, per series (from the
    summary's ``intent``), e.g. ``"a character is not answered when all its windows have top
    p < 0.55 or c10 < 0.50: avatar 3 of 5 answered (coverage 0.60), accuracy 0.67 on those, 0.40 on all
    5 with the rule off"``; None when no series has intent rows."""
    parts = []
    for s, v in series_summary.items():
        it = v.get("intent") or {}
        n_ans, n_ab = it.get("n_answered", 0), it.get("n_abstained", 0)
        if not n_ans + n_ab:
            continue
        acc, forced = it.get("accuracy_answered"), it.get("accuracy_all_windows")
        txt = f"{s} {n_ans} of {n_ans + n_ab} answered (coverage {it['coverage']:.2f})"
        if acc is not None and math.isfinite(acc):
            txt += f", accuracy {acc:.2f} on those"
        if rule and forced is not None and math.isfinite(forced):
            txt += f", {forced:.2f} on all {n_ans + n_ab} with the rule off"
        parts.append(txt)
    if not parts:
        return None
    from rangebench.intent.classifier import rule_text

    head = (f"a character is not answered when all its windows have {rule_text(rule)}" if rule
            else "no abstain rule: every character with a window is answered")
    return f"{head}: {'; '.join(parts)}"


def character_keys(rows: list[dict]) -> list[str]:
    """The character each row belongs to, the unit the bootstrap resamples: a Park row is
    one character in one sequence; a Resort row is one sequence of a clip's subject
    (``cluster_id``), and a subject's sequences move together. A row without ids is a
    character of its own."""
    def key(i: int, r: dict) -> str:
        if r.get("cluster_id") is not None:
            return str(r["cluster_id"])
        return f"{r.get('sequence', 0)}:{r.get('character_id', f'row {i}')}"
    return [key(i, r) for i, r in enumerate(rows)]


def bin_table(rows: list[dict], edges: np.ndarray, rng: np.random.Generator, n_boot: int = 1000,
              ap_fn: Callable[[float, float, str], dict | None] | None = None,
              threshold: float = 0.5) -> tuple[list[dict], dict]:
    """Bin rows by ``distance_m`` and aggregate per bin and source series, and fit each
    series' detection-vs-range curve (``evaluate.range_fit``).

    One character-cluster bootstrap per series (``n_boot`` resamples of whole characters)
    gives every interval: the bins' (``detection_rate`` mean of the characters' rates,
    ``visible_keypoints`` mean over characters matched at least once, intent accuracy;
    bins with fewer than ``MIN_CHARACTERS_FOR_CI`` characters get none and are flagged
    ``few_characters``) and the summary's D50 / D90 (where the fitted rate falls through
    0.5 / 0.9), keypoint range and intent range, each None with a note when the data
    cannot place it. ``oks_ap`` comes from ``ap_fn(lo_m, hi_m, series)``.
    """
    table: list[dict] = []
    b_of = assign_bins([r["distance_m"] for r in rows], edges)
    fits: dict[str, range_fit.CurveFit] = {}
    summary: dict = {"threshold": threshold, "series": {}, "n_boot": n_boot,
                     "n_rows_outside_bins": int(np.sum(b_of < 0)), "ci_level": range_fit.CI_LEVEL,
                     "interval_method": "character-cluster bootstrap, expanded percentile interval"}
    for s in _series_of(rows):
        idx = [i for i, r in enumerate(rows) if r["source"] == s]
        srows = [rows[i] for i in idx]
        weights, scheme = range_fit.cluster_weights(character_keys(srows),
                                                    [int(r.get("sequence", 0)) for r in srows], rng, n_boot)
        sb = b_of[idx]
        for bi in range(len(edges) - 1):
            members = np.nonzero(sb == bi)[0]
            table.append(_bin_entry(srows, members, weights, float(edges[bi]), float(edges[bi + 1]), s, ap_fn))
        summary["series"][s], fits[s] = series_summary(srows, weights, scheme,
                                                       [e for e in table if e["series"] == s], threshold)
    summary["series_differences"] = series_differences(fits, summary["series"])
    return table, summary


def series_differences(fits: dict[str, range_fit.CurveFit], series: dict[str, dict]) -> list[dict]:
    """D50 of every later series minus the first's (avatar minus real cutout reads as
    ``real cutout - avatar``), unpaired: different characters, resampled independently.
    ``[{"a", "b", "d50_diff_m", "d50_diff_ci_m", "note"}]``."""
    names = list(fits)
    out = []
    for b in names[1:]:
        a = names[0]
        d = {"a": a, "b": b, "d50_diff_m": None, "d50_diff_ci_m": [None, None], "note": None}
        unplaced = [f"{n}'s D50 is not placed" for n in (a, b) if series[n]["d50_m"] is None]
        if unplaced:
            out.append(dict(d, note="; ".join(unplaced)))
            continue
        diff = range_fit.crossing_difference(fits[a], fits[b])
        out.append(dict(d, d50_diff_m=diff["diff_m"], d50_diff_ci_m=diff["diff_ci_m"], note=diff["note"]))
    return out


def _bin_entry(srows: list[dict], members: np.ndarray, weights: np.ndarray, lo: float, hi: float, s: str,
               ap_fn) -> dict:
    """One bin of one series; intervals from the series' bootstrap ``weights`` (B, n_rows)."""
    sel = [srows[i] for i in members]
    w = weights[:, members]
    det = np.array([r["detection_rate"] for r in sel], float)
    kp = np.array([r["visible_keypoints"] for r in sel], float)
    few = 0 < len(sel) < MIN_CHARACTERS_FOR_CI
    entry = {
        "bin": bin_label(lo, hi), "lo_m": lo, "hi_m": hi, "series": s,
        "n_characters": len(sel), "n_frames": int(sum(r["n_frames"] for r in sel)), "few_characters": few,
        "mean_distance_m": nanmean([r["distance_m"] for r in sel]),
        "detection_rate": nanmean(det), "detection_rate_ci": _cluster_ci(det, w, few, proportion=True),
        "visible_keypoints": nanmean(kp), "visible_keypoints_ci": _cluster_ci(kp, w, few),
        "n_with_keypoints": int(np.isfinite(kp).sum()),
        "oks_mean": nanmean([r["oks"] for r in sel]),
        "oks_ap": math.nan, "oks_ap50": math.nan,
        **intent_columns(sel, w),
        **signalling_columns(sel, w),
    }
    if ap_fn is not None and sel:
        ap = ap_fn(lo, hi, s)
        if ap is not None:
            entry["oks_ap"], entry["oks_ap50"] = ap["ap"], ap["ap50"]
    return entry


def cluster_means(values, weights: np.ndarray) -> np.ndarray:
    """Mean of the finite ``values`` (n,) in each resample (B,): ``weights`` (B, n) say how
    often each value is drawn; NaN where a resample draws none of them."""
    v = np.asarray(values, float)
    ok = np.isfinite(v)
    w = weights[:, ok]
    tot = w.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(tot > 0, (w @ v[ok]) / tot, np.nan)


def _cluster_ci(values, weights: np.ndarray, few: bool, proportion: bool = False) -> list[float]:
    """The interval of a bin mean over the character resamples; none for a bin of fewer
    than ``MIN_CHARACTERS_FOR_CI`` characters (one or two characters cannot show a spread).
    A ``proportion`` (a rate in [0, 1]) is widened to at least the Wilson interval with
    the characters as the trials: 11 of 11 characters always detected still leave room
    for a population that is missed a quarter of the time, which resampling alone (all
    resamples 1.0) would hide."""
    v = np.asarray(values, float)
    n = int(np.isfinite(v).sum())
    if few or n < MIN_CHARACTERS_FOR_CI:
        return [math.nan, math.nan]
    lo, hi = range_fit.interval_of(cluster_means(values, weights), n)
    if proportion:
        w_lo, w_hi = range_fit.wilson_interval(float(np.nanmean(v)), n)
        lo, hi = min(lo, w_lo), max(hi, w_hi)
    return [lo, hi]


def series_summary(srows: list[dict], weights: np.ndarray, scheme: str, bins: list[dict],
                   threshold: float = 0.5) -> tuple[dict, range_fit.CurveFit]:
    """A series' fitted ranges: D50 / D90 of detection against log slant range, the
    keypoint range (half the visible frames with >= 8 keypoints), the intent range, and
    the pixel height at which detection reaches 0.5, each with its interval or a note;
    the fit; and the sequences that would narrow the D50 interval to +-5 m. Returns the
    summary and the detection curve's fit."""
    dist = _col(srows, "distance_m")
    det = _curve(srows, weights, scheme, np.log(dist), _col(srows, "n_matched"))
    out = {"n_characters": len(srows), "n_sequences": len({int(r.get("sequence", 0)) for r in srows})}
    for name, est in det.ranges(RANGE_LEVELS, np.exp, what="the detection rate").items():
        out.update(_range_fields(name, est, "m"))
    out["fit"] = det.summary()
    out["curve"] = _curve_points(det)
    kpt = _curve(srows, weights, scheme, np.log(dist), _col(srows, "n_frames_kpts8"))
    out.update(_range_fields("k8", kpt.ranges({"k8": KPT_LEVEL}, np.exp, what=(
        f"the share of visible frames with >= {KPT_RANGE_MIN} of 17 keypoints"))["k8"], "m"))
    out.update(_intent_range(srows, weights, scheme))
    px = _curve(srows, weights, scheme, -np.log(_col(srows, "pixel_height")), _col(srows, "n_matched"))
    h50 = px.ranges({"h50": threshold}, lambda x: np.exp(-x), "px", "the detection rate", ("largest", "smallest"))["h50"]
    if px.fit is None:
        h50["note"] = "no row carries a person pixel height (Resort rows give the tracked person's distance only)"
    out.update(_range_fields("h50", h50, "px"))
    out["fit_pixel_height"] = px.summary("px", lambda x: np.exp(-x), range_fit.FIT_MODEL_PX)
    out["sequences_for_5m"] = range_fit.sequences_for_target(out["d50_ci_m"], det.obs.n_clusters,
                                                             out["n_sequences"])
    out.update(_legacy_crossing(bins, weights, threshold))
    out["detection_rate"] = nanmean([r["detection_rate"] for r in srows])
    out["intent"] = intent_summary(srows)
    out["signalling"] = signalling_summary(srows, weights)
    return out, det


def _col(srows: list[dict], key: str) -> np.ndarray:
    """A numeric column of the rows (n,), NaN where missing or None; never <= 0 for a log."""
    v = np.array([_num(r.get(key)) for r in srows], float)
    return np.where(v > 0, v, np.nan) if key in ("distance_m", "pixel_height") else v


def _curve(srows: list[dict], weights: np.ndarray, scheme: str, x: np.ndarray, k: np.ndarray,
           n: np.ndarray | None = None) -> range_fit.CurveFit:
    """The fitted curve of ``k`` successes of ``n`` trials (default the rows' frames) per
    row against the stimulus ``x`` (n_rows,)."""
    n = _col(srows, "n_frames") if n is None else n
    obs, keep = range_fit.observations(x, k, n, character_keys(srows))
    return range_fit.CurveFit.of(obs, weights[:, keep], scheme)


def _num(v) -> float:
    return math.nan if v is None else float(v)


def _range_fields(name: str, est: dict, unit: str) -> dict:
    """``{name}_{unit}``, ``{name}_ci_{unit}``, ``{name}_note``, ``{name}_bracket_{unit}``."""
    return {f"{name}_{unit}": est["value"], f"{name}_ci_{unit}": est["ci"], f"{name}_note": est["note"],
            f"{name}_bracket_{unit}": est["bracket"]}


def _intent_range(srows: list[dict], weights: np.ndarray, scheme: str) -> dict:
    """Where intent accuracy over the answered characters falls below 0.5 (one trial each)."""
    answered = np.array([r.get("intent_pred") is not None for r in srows])
    ok = np.array([float(r.get("intent_pred") == r.get("intent")) for r in srows])
    fit = _curve(srows, weights, scheme, np.log(_col(srows, "distance_m")), ok, answered.astype(float))
    if fit.fit is None:
        return _range_fields("intent50", {"value": None, "ci": [None, None], "bracket": None,
                                          "note": "no character was answered by an intent classifier"}, "m")
    est = fit.ranges({"intent50": INTENT_LEVEL}, np.exp, what="intent accuracy")["intent50"]
    return _range_fields("intent50", est, "m")


def _curve_points(fit: range_fit.CurveFit, n: int = 40) -> dict | None:
    """The fitted detection curve and its 95% band on ``n`` ranges over the data's span."""
    if fit.fit is None:
        return None
    grid = np.linspace(fit.obs.x.min(), fit.obs.x.max(), n)
    band = fit.band(grid)
    if band is None:
        return None
    return {"range_m": np.exp(grid).round(3).tolist(), "p": band["p"].round(5).tolist(),
            "lo": band["lo"].round(5).tolist(), "hi": band["hi"].round(5).tolist()}


def _legacy_crossing(bins: list[dict], weights: np.ndarray, threshold: float) -> dict:
    """The old estimator (linear interpolation between bin means, ``binning.first_crossing``),
    kept one release so that readers of ``drop_below_range_m`` go on working: it draws
    straight lines across empty bins and its intervals are too narrow; use ``d50_m``."""
    x = np.array([_num(e["mean_distance_m"]) for e in bins])
    r = np.array([_num(e["detection_rate"]) for e in bins])
    first = next((i for i in range(len(bins)) if np.isfinite(r[i])), None)
    lower = bins[first]["lo_m"] if first is not None else None
    rng_m = first_crossing(x, r, threshold, lower)
    return {"drop_below_range_m": rng_m, "drop_below_range_ci_m": [math.nan, math.nan],
            "drop_below_range_deprecated": "bin-mean interpolation, kept for one release; its interval is no "
                                           "longer computed: use d50_m and d50_ci_m"}


def range_text(v: dict, name: str = "d50", short: bool = False) -> str:
    """``"D50 55 m [46, 61] (8 characters)"``, or the note when the data cannot place it:
    ``"D50 not placed: 2 characters cannot place it: ..."`` (``short``: ``"D50 not placed
    (between 57 and 183 m)"``)."""
    r, ci = v.get(f"{name}_m"), v.get(f"{name}_ci_m") or [None, None]
    n = (v.get("fit") or {}).get("n_characters", v.get("n_characters"))
    if r is None and short:
        return f"{name.upper()} not placed ({bracket_text(v.get(f'{name}_bracket_m'))})"
    if r is None:
        return f"{name.upper()} not placed: {v.get(f'{name}_note') or 'no fit'}"
    return f"{name.upper()} {r:.0f} m [{ci[0]:.0f}, {ci[1]:.0f}] ({n} characters)"


def bracket_text(br) -> str:
    """``"between 57 and 183 m"``, ``"beyond 80 m"``, ``"before 30 m"`` from a bracket [lo, hi]."""
    lo, hi = br or [None, None]
    if lo is not None and hi is not None:
        return f"between {lo:.0f} and {hi:.0f} m"
    if lo is not None:
        return f"beyond {lo:.0f} m"
    return f"before {hi:.0f} m" if hi is not None else "no characters"

