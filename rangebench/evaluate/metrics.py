"""Per-character (per sequence) metrics and the binned table.

Rows are plain dicts (one per character per sequence) so that they go straight into
``metrics.json`` / ``metrics.csv``; NaN means "not defined" (e.g. visible keypoints of
a character that was never matched) and becomes null in JSON.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from rangebench.binning import assign_bins, bin_label, bootstrap_means, first_crossing, interval
from rangebench.evaluate.matching import IOU_MATCH, KPT_CONF_VISIBLE, match_frame, oks, visible_keypoints
from rangebench.runfolder import GroundTruthSet, is_visible  # noqa: F401  (the ground truth's owner)
from rangebench.types import PoseDetections

C10_CONFIDENT = 0.8  # c10 threshold for the "confident" accuracy/coverage columns
SERIES_ORDER = ("avatar", "real cutout", "rendered cutout", "cutout", "real")
# view elevation bins (deg above the horizontal, seen from the person) for the perspective split
ELEVATION_BINS_DEG = ((0.0, 20.0), (20.0, 40.0), (40.0, 90.01))


def annotation_series(ann: dict) -> str:
    """The series of a ground-truth annotation; runs made before series existed say only
    ``source`` (``avatar`` / ``cutout``)."""
    return ann.get("series") or ann.get("source", "avatar")


@dataclass
class FrameMatch:
    """Matching result of one frame: for each GT annotation of the frame (in
    ``GroundTruthSet.by_frame`` order) the detection index (-1 none), IoU and OKS."""

    ann_idx: np.ndarray  # (n_gt,) indices into GroundTruthSet.annotations
    det_idx: np.ndarray  # (n_gt,)
    iou: np.ndarray  # (n_gt,)
    oks: np.ndarray  # (n_gt,) NaN where unmatched


def match_frames(gt: GroundTruthSet, dets_by_frame: dict[int, PoseDetections], frames: Sequence[int],
                 iou_min: float = IOU_MATCH) -> dict[int, FrameMatch]:
    """Optimal IoU matching on every evaluated frame, with the OKS of each match."""
    out = {}
    for f in frames:
        idx, xyxy, kxy, vis = gt.frame_arrays(f)
        dets = dets_by_frame.get(int(f), PoseDetections.empty())
        det_for, iou = match_frame(xyxy, dets.xyxy_px, iou_min)
        ok = np.full(len(idx), np.nan)
        for j, d in enumerate(det_for):
            if d >= 0:
                area = float(gt.annotations[idx[j]].get("area") or (xyxy[j, 2] - xyxy[j, 0]) * (xyxy[j, 3] - xyxy[j, 1]))
                ok[j] = oks(kxy[j], vis[j], dets.kpt_xy_px[d], area)
        out[int(f)] = FrameMatch(np.asarray(idx, np.int64), det_for, iou, ok)
    return out


def _nanmean(v) -> float:
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else math.nan


def park_rows(gt: GroundTruthSet, dets_by_frame: dict[int, PoseDetections],
              matches: dict[int, FrameMatch]) -> list[dict]:
    """One row per character per sequence over the evaluated frames where it is visible
    (has an annotation): ``detection_rate`` = matched / visible frames,
    ``visible_keypoints`` = mean number of keypoints with confidence > 0.5 over the
    matched frames (NaN if never matched), ``distance_m`` = mean GT slant range."""
    acc: dict[tuple[int, int], dict] = {}
    for f in sorted(matches):
        m = matches[f]
        dets = dets_by_frame.get(f, PoseDetections.empty())
        nvis = visible_keypoints(dets.kpt_conf, KPT_CONF_VISIBLE) if len(dets) else np.zeros(0)
        for j, ai in enumerate(m.ann_idx):
            a = gt.annotations[ai]
            key = (int(a.get("sequence", 0)), int(a.get("character_id", 0)))
            r = acc.setdefault(key, {"sequence": key[0], "character_id": key[1], "source": annotation_series(a),
                                     "intent": a.get("intent"), "static": bool(a.get("static", False)),
                                     "source_view_elevation_deg": a.get("source_view_elevation_deg"),
                                     "frames": [], "matched": [], "kpts": [], "elev": [],
                                     "dist": [], "ground": [], "height": [], "oks": [], "fits": []})
            r["frames"].append(f)
            d = int(m.det_idx[j])
            r["matched"].append(d >= 0)
            if d >= 0:
                r["kpts"].append(float(nvis[d]))
                r["oks"].append(float(m.oks[j]))
            r["dist"].append(float(a.get("distance_m", math.nan)))
            r["ground"].append(float(a.get("ground_range_m", math.nan)))
            r["height"].append(float(a.get("pixel_height", math.nan)))
            r["fits"].append(bool(a.get("fits_in_tile", True)))
            r["elev"].append(float(a.get("view_elevation_deg", math.nan)))
    rows = []
    for key in sorted(acc):
        r = acc[key]
        n = len(r["frames"])
        nm = int(np.sum(r["matched"]))
        rows.append({
            "sequence": r["sequence"], "character_id": r["character_id"], "source": r["source"],
            "intent": r["intent"], "n_frames": n, "n_matched": nm,
            "detection_rate": nm / n if n else math.nan,
            "visible_keypoints": _nanmean(r["kpts"]),
            "oks": _nanmean(r["oks"]),
            "distance_m": _nanmean(r["dist"]),
            "distance_min_m": float(np.nanmin(r["dist"])) if n and np.isfinite(r["dist"]).any() else math.nan,
            "distance_max_m": float(np.nanmax(r["dist"])) if n and np.isfinite(r["dist"]).any() else math.nan,
            "ground_range_m": _nanmean(r["ground"]),
            "pixel_height": _nanmean(r["height"]),
            "fits_in_tile_fraction": float(np.mean(r["fits"])) if n else math.nan,
            "view_elevation_deg": _nanmean(r["elev"]), "source_view_elevation_deg": r["source_view_elevation_deg"],
            "static": r["static"],
            "first_frame": int(r["frames"][0]), "last_frame": int(r["frames"][-1]),
            "intent_pred": None, "intent_abstained": False, "intent_pred_all_windows": None, "c10": math.nan,
            "n_intent_windows": 0, "n_intent_windows_answered": 0,
        })
    return rows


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


def resort_rows(track_det: dict[int, int | None], dets_by_frame: dict[int, PoseDetections],
                sequences: Sequence[tuple[int, int, int]], frames: Sequence[int],
                distance_by_frame: dict[int, float], gt_distance_by_frame: dict[int, float] | None = None,
                intent: str | None = None, series: str = "real",
                subjects: dict[int, tuple[int, str | None]] | None = None) -> list[dict]:
    """One row per sequence of the central track (the paper's Resort protocol):
    ``detection_rate`` = fraction of evaluated frames where the track is alive,
    ``visible_keypoints`` over tracked frames, ``distance_m`` = mean per-frame foot
    distance from geometry over tracked frames (``gt_distance_m`` over all frames when
    ground truth exists). A sequence whose track is never alive has no geometric
    distance; it is binned by its GT distance when there is one (``distance_source``
    says which), so that misses are not dropped from the bins. ``sequences``:
    (index, frame_start, frame_stop);
    ``subjects``: sequence -> (character id, intent) of its clip's subject (default
    character 0 with ``intent``)."""
    fset = sorted(int(f) for f in frames)
    rows = []
    for s, a, b in sequences:
        fs = [f for f in fset if a <= f < b]
        if not fs:
            continue
        alive = [f for f in fs if track_det.get(f) is not None]
        kp = [float(visible_keypoints(dets_by_frame[f].kpt_conf[[track_det[f]]])[0]) for f in alive]
        dist = [distance_by_frame.get(f, math.nan) for f in alive]
        gd = [gt_distance_by_frame.get(f, math.nan) for f in fs] if gt_distance_by_frame else []
        cid, sub_intent = (subjects or {}).get(int(s), (0, intent))
        geo_m, gt_m = _nanmean(dist), (_nanmean(gd) if gd else math.nan)
        src = "geometry" if math.isfinite(geo_m) else ("ground_truth" if math.isfinite(gt_m) else None)
        rows.append({
            "sequence": int(s), "character_id": int(cid), "source": series, "intent": sub_intent,
            "n_frames": len(fs), "n_matched": len(alive), "detection_rate": len(alive) / len(fs),
            "visible_keypoints": _nanmean(kp), "oks": math.nan,
            "distance_m": geo_m if src == "geometry" else gt_m, "distance_source": src,
            "geometry_distance_m": geo_m,
            "distance_min_m": float(np.nanmin(dist)) if np.isfinite(dist).any() else math.nan,
            "distance_max_m": float(np.nanmax(dist)) if np.isfinite(dist).any() else math.nan,
            "gt_distance_m": gt_m,
            "ground_range_m": math.nan, "pixel_height": math.nan, "fits_in_tile_fraction": math.nan,
            "first_frame": fs[0], "last_frame": fs[-1],
            "intent_pred": None, "intent_abstained": False, "intent_pred_all_windows": None, "c10": math.nan,
            "n_intent_windows": 0, "n_intent_windows_answered": 0,
        })
    return rows


def _series_of(rows: list[dict]) -> list[str]:
    present = {r["source"] for r in rows}
    return [s for s in SERIES_ORDER if s in present] + sorted(present - set(SERIES_ORDER))


def intent_columns(sel: list[dict], rng: np.random.Generator, n_boot: int) -> dict:
    """The intent columns of one bin's rows. ``intent_accuracy`` (with a bootstrap
    interval), ``c10_mean`` and the c10 >= 0.8 columns are over the answered rows
    (``intent_pred`` set); ``n_intent_abstained`` counts the rows the classifier's abstain
    rule left unanswered, ``intent_coverage`` = answered / (answered + abstained) and
    ``intent_accuracy_all_windows`` is the accuracy of the same rows with the rule off."""
    ip = [(r["intent_pred"], r["intent"], r["c10"]) for r in sel if r.get("intent_pred") is not None]
    correct = np.array([p == t for p, t, _ in ip], float)
    c10 = np.array([c for _, _, c in ip], float)
    conf = np.isfinite(c10) & (c10 >= C10_CONFIDENT)
    boot_i = bootstrap_means(correct, rng, n_boot)
    n_ab = sum(1 for r in sel if r.get("intent_abstained"))
    forced = [r["intent_pred_all_windows"] == r["intent"] for r in sel if r.get("intent_pred_all_windows")]
    return {"intent_accuracy": _nanmean(correct), "intent_accuracy_ci": list(interval(boot_i)),
            "n_intent": len(ip), "n_intent_abstained": n_ab,
            "intent_coverage": len(ip) / (len(ip) + n_ab) if ip or n_ab else math.nan,
            "intent_accuracy_all_windows": _nanmean(np.array(forced, float)),
            "c10_mean": _nanmean(c10),
            "acc_at_c10_0.8": _nanmean(correct[conf]) if len(ip) else math.nan,
            "coverage_c10_0.8": float(conf.mean()) if len(ip) else math.nan}


def intent_summary(rows: list[dict]) -> dict:
    """Intent over all of a series' rows: ``n_answered`` and ``accuracy_answered`` (rows
    the classifier answered), ``n_abstained``, ``coverage`` = answered / (answered +
    abstained), and ``accuracy_all_windows`` (the same rows, abstain rule off)."""
    ans = [r["intent_pred"] == r["intent"] for r in rows if r.get("intent_pred") is not None]
    n_ab = sum(1 for r in rows if r.get("intent_abstained"))
    forced = [r["intent_pred_all_windows"] == r["intent"] for r in rows if r.get("intent_pred_all_windows")]
    return {"n_answered": len(ans), "n_abstained": n_ab,
            "coverage": len(ans) / (len(ans) + n_ab) if ans or n_ab else math.nan,
            "accuracy_answered": _nanmean(np.array(ans, float)),
            "accuracy_all_windows": _nanmean(np.array(forced, float))}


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


def bin_table(rows: list[dict], edges: np.ndarray, rng: np.random.Generator, n_boot: int = 1000,
              ap_fn: Callable[[float, float, str], dict | None] | None = None,
              threshold: float = 0.5) -> tuple[list[dict], dict]:
    """Bin rows by ``distance_m`` and aggregate per bin and source series.

    Each bin/series entry: ``n_characters``, ``detection_rate`` (mean of the
    characters' rates) and ``visible_keypoints`` (mean over characters matched at
    least once) with bootstrap 95% intervals over characters, ``oks_ap`` from
    ``ap_fn(lo_m, hi_m, series)``, and the intent columns. The summary gives, per
    series, the range where the detection rate first drops below ``threshold`` with
    a bootstrap interval (characters resampled within each bin).
    """
    series = _series_of(rows)
    k = len(edges) - 1
    b_of = assign_bins([r["distance_m"] for r in rows], edges)
    table: list[dict] = []
    summary: dict = {"threshold": threshold, "series": {}, "n_boot": n_boot,
                     "n_rows_outside_bins": int(np.sum(b_of < 0))}
    for s in series:
        boot_rates = np.full((n_boot, k), np.nan)
        x_pos = np.full(k, np.nan)
        rates = np.full(k, np.nan)
        for bi in range(k):
            lo, hi = float(edges[bi]), float(edges[bi + 1])
            sel = [r for r, b in zip(rows, b_of) if b == bi and r["source"] == s]
            det = np.array([r["detection_rate"] for r in sel], float)
            kp = np.array([r["visible_keypoints"] for r in sel], float)
            boot_d = bootstrap_means(det, rng, n_boot)
            boot_k = bootstrap_means(kp, rng, n_boot)
            boot_rates[:, bi] = boot_d
            rates[bi] = _nanmean(det)
            x_pos[bi] = _nanmean([r["distance_m"] for r in sel])
            entry = {
                "bin": bin_label(lo, hi), "lo_m": lo, "hi_m": hi, "series": s,
                "n_characters": len(sel), "n_frames": int(sum(r["n_frames"] for r in sel)),
                "mean_distance_m": x_pos[bi],
                "detection_rate": rates[bi], "detection_rate_ci": list(interval(boot_d)),
                "visible_keypoints": _nanmean(kp), "visible_keypoints_ci": list(interval(boot_k)),
                "n_with_keypoints": int(np.isfinite(kp).sum()),
                "oks_mean": _nanmean([r["oks"] for r in sel]),
                "oks_ap": math.nan, "oks_ap50": math.nan,
                **intent_columns(sel, rng, n_boot),
            }
            if ap_fn is not None and sel:
                ap = ap_fn(lo, hi, s)
                if ap is not None:
                    entry["oks_ap"], entry["oks_ap50"] = ap["ap"], ap["ap50"]
            table.append(entry)
        first = next((i for i in range(k) if np.isfinite(rates[i])), None)
        lower = float(edges[first]) if first is not None else None
        rng_m = first_crossing(x_pos, rates, threshold, lower)
        boot_x = np.array([first_crossing(x_pos, br, threshold, lower) for br in boot_rates])
        never = int(np.sum(~np.isfinite(boot_x)))
        summary["series"][s] = {
            "drop_below_range_m": rng_m,
            "drop_below_range_ci_m": list(interval(boot_x)) if never < n_boot else [math.nan, math.nan],
            "n_boot_never_below": never,
            "n_characters": int(sum(1 for r in rows if r["source"] == s)),
            "detection_rate": _nanmean([r["detection_rate"] for r in rows if r["source"] == s]),
            "intent": intent_summary([r for r in rows if r["source"] == s]),
        }
    return table, summary
