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

from rangebench.errors import RangebenchError, file_error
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
    """What produced a run's numbers: ``park_a: yolo11n-pose.pt openvino int8, uniform 640/128 px @ 640``."""
    stride = "" if int(m.get("stride", 1)) == 1 else f", stride {m['stride']}"
    return (f"{Path(m['run']).name}: {Path(m['model']).name} {m.get('backend', '?')} {m.get('precision', 'auto')}, "
            f"{tiling_label(m)}{stride}")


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
        cur["d50_m"] = _num(summ.get("drop_below_range_m"))
        cur["d50_ci_m"] = [_num(v) for v in (summ.get("drop_below_range_ci_m") or [None, None])]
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
    return {"bins": labels, "bin_edges_m": edges, "runs": runs}
