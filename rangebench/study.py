"""An adaptive range study (``rangebench study``): place and evaluate one Park sequence at
a time, aim each next sequence's characters at the ranges that narrow the D50 / D90
intervals most, and stop when the D50 interval is as narrow as asked.

The aim is a simple Psi/QUEST-style rule on the character-cluster bootstrap of
``evaluate.range_fit``: the first sequence spreads its characters over the whole range;
every later one places them uniformly (over the placement bins) between the lower end of
the D90 interval and the upper end of the D50 interval, widened by half that span on
each side and to at least ``MIN_WINDOW_M``, so that the curve's slope stays measured and
some spread over the range is kept. Where the D50 cannot be placed yet, the window is the
bracket the characters give, widened the same way. Each step is a run folder of its own
(``step_00`` ...) placed with its own seed; the steps' rows are pooled (each step a
sequence of its own) and refitted after every step. The plan, every step's estimate and
the stopping reason go into ``study.json``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from rangebench import progress, protocols, runio
from rangebench import runfolder as rf
from rangebench.binning import parse_bins
from rangebench.errors import RangebenchError, field_error
from rangebench.evaluate.metrics import bin_table, range_text
from rangebench.evaluate.pipeline import EvalOptions, run_eval
from rangebench.place.config import PlaceConfig
from rangebench.place.run import run_place

MIN_WINDOW_M = 20.0
STUDY_VERSION = 1


@dataclass(frozen=True)
class StudyOptions:
    """What ``rangebench study`` can be told. ``place``: the placement of every step (its
    ``seed`` is the study's; step k is placed with seed + k, one sequence, aimed by
    ``range_m``); ``detector`` / ``tiles`` / ``tiling``: as for eval."""

    out: Path
    place: PlaceConfig = field(default_factory=PlaceConfig)
    target_ci_m: float = 5.0  # stop when the D50 interval's half-width is at most this
    max_sequences: int = 8
    series: str = "avatar"
    stride: int = 1
    bins: str = "10m"
    n_boot: int = 1000
    detector: object = None
    tiles: object = None
    tiling: object = None
    progress: bool = True

    def __post_init__(self):
        if not self.target_ci_m > 0:
            raise field_error("target_ci_m", f"expected > 0 m, got {self.target_ci_m}")
        if self.max_sequences < 1:
            raise field_error("max_sequences", f"expected at least 1, got {self.max_sequences}")
        if int(self.stride) < 1:
            raise field_error("stride", f"expected an integer >= 1, got {self.stride}")


def run_study(opts: StudyOptions) -> dict:
    """Place and evaluate sequence after sequence until the D50 interval of ``opts.series``
    is within +-``target_ci_m`` or ``max_sequences`` are done; returns ``study.json``."""
    out = Path(opts.out)
    if out.exists() and any(out.iterdir()):
        raise RangebenchError(f"{out}: exists and is not empty; a study writes a folder of its own "
                              "(choose another --out)")
    parse_bins(opts.bins)  # one line on bad bins before any work
    out.mkdir(parents=True, exist_ok=True)
    t0, rows, steps, window = time.perf_counter(), [], [], None
    reason = f"max_sequences ({opts.max_sequences}) reached before the D50 interval was within +-{opts.target_ci_m:g} m"
    for k in range(opts.max_sequences):
        step_rows = _run_step(opts, out / f"step_{k:02d}", k, window)
        rows += [dict(r, sequence=k, study_step=k) for r in step_rows]
        est = estimate(rows, opts)
        steps.append({"step": k, "run": f"step_{k:02d}", "seed": opts.place.seed + k, "placed_range_m": window,
                      "n_characters": len(step_rows), **est})
        progress.message(f"study step {k + 1}: {opts.series} {est['text']}")
        if est["d50_half_width_m"] is not None and est["d50_half_width_m"] <= opts.target_ci_m:
            reason = (f"the D50 interval is within +-{opts.target_ci_m:g} m (+-{est['d50_half_width_m']:.1f} m) "
                      f"after {k + 1} sequences")
            break
        window = next_window(est, rows, opts.series)
    doc = _document(opts, steps, reason, rows, time.perf_counter() - t0)
    rf.write_study(out, doc)
    return doc


def _run_step(opts: StudyOptions, run_dir: Path, k: int, window) -> list[dict]:
    """Place one sequence (seed + k, aimed at ``window``) and evaluate it; its rows."""
    cfg = replace(opts.place, seed=opts.place.seed + k, sequences=1, range_m=window)
    run_place(cfg, run_dir, show_progress=opts.progress, protocol=protocols.for_scene)
    run_eval(EvalOptions(run=run_dir, bins=opts.bins, detector=opts.detector, tiles=opts.tiles, tiling=opts.tiling,
                         stride=opts.stride, rerun=False, intent=False, seed=opts.place.seed, n_boot=opts.n_boot,
                         progress=opts.progress), protocols.get)
    return rf.read_metrics_rows(run_dir)


def estimate(rows: list[dict], opts: StudyOptions) -> dict:
    """The pooled rows' D50 / D90 of ``opts.series`` with intervals (``bin_table``'s fit)."""
    _, summary = bin_table(rows, parse_bins(opts.bins), np.random.default_rng(opts.place.seed), opts.n_boot)
    s = summary["series"].get(opts.series)
    if s is None:
        return {"d50_m": None, "d50_ci_m": [None, None], "d90_m": None, "d90_ci_m": [None, None],
                "d50_half_width_m": None, "d50_note": f"no {opts.series} characters yet", "d50_bracket_m": None,
                "n_characters_pooled": 0, "text": f"no {opts.series} characters yet"}
    ci = s["d50_ci_m"]
    half = (ci[1] - ci[0]) / 2 if ci[0] is not None else None
    return {"d50_m": s["d50_m"], "d50_ci_m": ci, "d90_m": s["d90_m"], "d90_ci_m": s["d90_ci_m"],
            "d50_half_width_m": half, "d50_note": s["d50_note"], "d50_bracket_m": s["d50_bracket_m"],
            "n_characters_pooled": s["fit"]["n_characters"],
            "text": f"{range_text(s, 'd50', short=True)}; {range_text(s, 'd90', short=True)}"}


def next_window(est: dict, rows: list[dict], series: str) -> list[float] | None:
    """The slant ranges [lo, hi] m the next sequence's characters are placed in: from the
    D90 interval's lower end to the D50 interval's upper end, or the D50 bracket when it
    is not placed, widened by half its span each side and to >= ``MIN_WINDOW_M``; None
    (the whole range) when nothing brackets it."""
    if est["d50_m"] is not None:
        lo = min(v for v in (est["d90_ci_m"][0], est["d50_ci_m"][0]) if v is not None)
        hi = est["d50_ci_m"][1]
    else:
        dist = [r["distance_m"] for r in rows
                if r["source"] == series and math.isfinite(r.get("distance_m") or math.nan)]
        br = est.get("d50_bracket_m") or [None, None]
        if not dist:
            return None
        lo = br[0] if br[0] is not None else min(dist) / 2
        hi = br[1] if br[1] is not None else max(dist) * 2
    pad = max((hi - lo) / 2, (MIN_WINDOW_M - (hi - lo)) / 2, 0.0)
    return [round(max(lo - pad, 0.0), 1), round(hi + pad, 1)]


def _document(opts: StudyOptions, steps: list[dict], reason: str, rows: list[dict], wall_s: float) -> dict:
    return {
        "study_version": STUDY_VERSION, "series": opts.series, "target_ci_m": opts.target_ci_m,
        "max_sequences": opts.max_sequences, "n_sequences": len(steps), "stop_reason": reason,
        "plan": {"rule": __doc__.split("\n\n")[1].replace("\n", " "), "min_window_m": MIN_WINDOW_M,
                 "place": opts.place.to_dict(), "stride": int(opts.stride), "bins": opts.bins, "n_boot": opts.n_boot},
        "steps": steps, "final": {k: v for k, v in steps[-1].items() if k not in ("step", "run", "seed")},
        "rows": rows, "wall_s": round(wall_s, 1), "git_revision": runio.git_revision(),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
