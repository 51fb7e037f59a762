"""Curves of several evaluated runs side by side (``rangebench compare``).

Reads each run's ``metrics.json`` (written by ``rangebench eval``) and lines up, per
distance bin, the detection rate and visible keypoints per series (with their 95%
bootstrap intervals), the range where the detection rate drops below 0.5, and the
unmatched detections per frame and precision. Each run is labelled with what produced
it: model, backend, precision, tiling.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from rangebench.detect.backend import DEFAULT_CONF
from rangebench.errors import RangebenchError, file_error
from rangebench.evaluate import range_fit
from rangebench.evaluate.metrics import character_keys
from rangebench.runfolder import read_json

METRICS = "metrics.json"


def load_metrics(run_dir: str | Path) -> dict:
    """``metrics.json`` of an evaluated run folder (one clear error when missing)."""
    path = Path(run_dir) / METRICS
    if not path.exists():
        raise file_error(path, "not found: evaluate the run first (rangebench eval --run "
                               f"{Path(run_dir)})")
    m = read_json(path, "eval metrics")
    for k in ("bins", "bin_edges_m", "summary", "model"):
        if k not in m:
            raise file_error(path, f"field {k!r} missing (written by an older rangebench?)")
    return m


def tiling_label(m: dict) -> str:
    """``uniform 640/128 px @ 640`` or ``adaptive (speed)``, from a metrics document."""
    tiling = m.get("tiling") or {"mode": "uniform"}  # eval writes it only for adaptive runs
    if tiling.get("mode", "uniform") == "uniform":
        return f"uniform {m.get('tile_px')}/{m.get('overlap_px')} px @ {m.get('imgsz')}"
    goal = (tiling.get("config") or {}).get("goal")
    return f"{tiling['mode']} ({goal} goal) @ {m.get('imgsz')}" if goal else str(tiling["mode"])


def run_label(m: dict) -> str:
    """What produced a run's numbers: ``park_a: yolo11n-pose.pt openvino int8, uniform 640/128 px @ 640``
    (``conf 0.5`` after the precision when the score threshold is not the default 0.25)."""
    stride = "" if int(m.get("stride", 1)) == 1 else f", stride {m['stride']}"
    conf = "" if m.get("conf") in (None, DEFAULT_CONF) else f" conf {m['conf']:g}"
    return (f"{Path(m['run']).name}: {Path(m['model']).name} {m.get('backend', '?')} {m.get('precision', 'auto')}"
            f"{conf}, {tiling_label(m)}{stride}")


def _num(v) -> float:
    return math.nan if v is None else float(v)


def run_curves(m: dict, labels: list[str], series: Sequence[str] | None) -> dict:
    """One run's values on the common bin axis ``labels``."""
    out = {"label": run_label(m), "run": m["run"], "series": {}}
    present = list(dict.fromkeys(b["series"] for b in m["bins"]))
    for s in (series or present):
        by = {b["bin"]: b for b in m["bins"] if b["series"] == s}
        if not by:
            continue
        cur = {}
        for key in ("detection_rate", "visible_keypoints"):
            cur[key] = [_num(by[lb][key]) if lb in by else math.nan for lb in labels]
            cur[f"{key}_ci"] = [[_num(v) for v in (by[lb].get(f"{key}_ci") or [None, None])] if lb in by
                                else [math.nan, math.nan] for lb in labels]
        cur["n_characters"] = [int(by[lb]["n_characters"]) if lb in by else 0 for lb in labels]
        summ = m["summary"]["series"].get(s, {})
        cur["d50_m"] = _num(summ.get("d50_m"))
        cur["d50_ci_m"] = [_num(v) for v in (summ.get("d50_ci_m") or [None, None])]
        cur["d50_note"] = summ.get("d50_note")
        out["series"][s] = cur
    u = m.get("unmatched") or {}
    ub = {b["bin"]: b for b in u.get("bins", [])}
    out["unmatched_per_frame"] = [_num(ub[lb]["unmatched_per_frame"]) if lb in ub else math.nan for lb in labels]
    out["unmatched_per_frame_ci"] = [[_num(v) for v in ub[lb]["unmatched_per_frame_ci"]] if lb in ub
                                     else [math.nan, math.nan] for lb in labels]
    out["precision"] = [_num(ub[lb]["precision"]) if lb in ub else math.nan for lb in labels]
    o = u.get("overall") or {}
    out["overall_unmatched_per_frame"] = _num(o.get("unmatched_per_frame"))
    out["overall_precision"] = _num(o.get("precision"))
    return out


def compare_runs(run_dirs: Sequence[str | Path], series: Sequence[str] | None = None) -> dict:
    """Curves of several evaluated runs on one bin axis: ``{"bins": [labels], "bin_edges_m",
    "runs": [run_curves ...]}``. The runs must share their distance bins."""
    if len(run_dirs) < 2:
        raise RangebenchError("compare: give at least two evaluated run folders")
    docs = [load_metrics(r) for r in run_dirs]
    edges = docs[0]["bin_edges_m"]
    for r, m in zip(run_dirs, docs):
        if m["bin_edges_m"] != edges:
            raise file_error(Path(r) / METRICS, f"bins {m.get('bins_spec')!r} differ from {Path(run_dirs[0]).name}'s "
                                                f"{docs[0].get('bins_spec')!r}: evaluate both with the same --bins")
    labels = list(dict.fromkeys(b["bin"] for b in docs[0]["bins"]))
    runs = [run_curves(m, labels, series) for m in docs]
    if series and not any(r["series"] for r in runs):
        raise RangebenchError(f"compare: no run has series {', '.join(series)}")
    diffs = [d50_difference(docs[0], m, s) for m, r in zip(docs[1:], runs[1:]) for s in r["series"]
             if s in runs[0]["series"]]
    return {"bins": labels, "bin_edges_m": edges, "runs": runs, "d50_differences": diffs}


def _series_rows(m: dict, series: str) -> list[dict]:
    rows = [r for r in m.get("rows", []) if r.get("source") == series]
    return sorted(rows, key=lambda r: (int(r.get("sequence", 0)), int(r.get("character_id", 0))))


def _paired(rows_a: list[dict], rows_b: list[dict]) -> bool:
    """Whether two runs' rows are the same characters at the same ranges (the same
    placement evaluated with another model, tiling or precision)."""
    key = lambda r: (int(r.get("sequence", 0)), int(r.get("character_id", 0)))  # noqa: E731
    return len(rows_a) == len(rows_b) and all(
        key(a) == key(b) and math.isclose(_num(a.get("distance_m")), _num(b.get("distance_m")), abs_tol=1e-6)
        for a, b in zip(rows_a, rows_b))


def _detection_fit(rows: list[dict], weights) -> range_fit.CurveFit:
    col = lambda key: [_num(r.get(key)) for r in rows]  # noqa: E731
    obs, keep = range_fit.observations(np.log(np.maximum(col("distance_m"), 1e-9)), col("n_matched"),
                                       col("n_frames"), character_keys(rows))
    return range_fit.CurveFit.of(obs, weights[:, keep], "characters resampled")


def d50_difference(ma: dict, mb: dict, series: str, n_boot: int = 1000, seed: int = 0) -> dict:
    """D50 of run b minus run a for one series, with a 95% interval: paired by character
    (the same resamples of characters refitted in both runs) where the runs share their
    placement, independent resamples otherwise. ``{"series", "a", "b", "paired",
    "n_characters", "diff_m", "diff_ci_m", "note"}``; ``diff_m`` None with the note when
    either D50 or the interval cannot be placed."""
    ra, rb = _series_rows(ma, series), _series_rows(mb, series)
    out = {"series": series, "a": Path(ma["run"]).name, "b": Path(mb["run"]).name, "paired": _paired(ra, rb),
           "n_characters": [len(ra), len(rb)], "diff_m": None, "diff_ci_m": [None, None], "note": None}
    if not ra or not rb:
        return dict(out, note="a run has no per-character rows for this series (evaluated by an older rangebench?)")
    unplaced = [f"{name}'s D50 is not placed" for name, m in ((out["a"], ma), (out["b"], mb))
                if (m["summary"]["series"].get(series) or {}).get("d50_m") is None]
    if unplaced:
        return dict(out, note="; ".join(unplaced))
    rng = np.random.default_rng(seed)
    wa, _ = range_fit.cluster_weights(character_keys(ra), [int(r.get("sequence", 0)) for r in ra], rng, n_boot)
    wb = wa if out["paired"] else range_fit.cluster_weights(
        character_keys(rb), [int(r.get("sequence", 0)) for r in rb], rng, n_boot)[0]
    return dict(out, **range_fit.crossing_difference(_detection_fit(ra, wa), _detection_fit(rb, wb)))


def difference_text(d: dict) -> str:
    """``"run_b - run_a (avatar): +60 m [48, 71], paired by character (80 characters)"``."""
    how = "paired by character" if d["paired"] else "unpaired (different placements)"
    head = f"{d['b']} - {d['a']} ({d['series']}): "
    if d["diff_m"] is None:
        return head + f"not placed: {d['note']}"
    n = d["n_characters"][0] if d["paired"] else "/".join(map(str, d["n_characters"]))
    return head + f"{d['diff_m']:+.0f} m [{d['diff_ci_m'][0]:+.0f}, {d['diff_ci_m'][1]:+.0f}], {how} ({n} characters)"
