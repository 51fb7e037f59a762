"""`rangebench compare`: several evaluated runs' curves in one figure."""

from __future__ import annotations

import math
from pathlib import Path
from typing import List

import typer
from rich import box
from rich.table import Table

from rangebench.commands._common import JSON_OPTION, emit, out_console


def _f(v, digits=1, unit=""):
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}{unit}"


def print_result(r: dict) -> None:
    """One row per run and series: D50 with its interval, overall unmatched/frame and precision."""
    for k, run in enumerate(r["runs"], 1):
        out_console.print(f"{k}  {run['label']}", highlight=False)
    t = Table(title="D50 (fitted detection curve, 95% interval over characters), per run", title_justify="left",
              box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("run", "series", "D50 m", "95% interval", "unm./frame", "precision"):
        t.add_column(col, justify="right" if col != "run" else "left", no_wrap=True)
    for k, run in enumerate(r["runs"], 1):
        for s, cur in run["series"].items():
            lo, hi = cur["d50_ci_m"]
            d50 = _f(cur["d50_m"]) if _f(cur["d50_m"]) != "—" else "not placed"
            t.add_row(str(k), s, d50, f"[{_f(lo)}, {_f(hi)}]" if _f(lo) != "—" else "—",
                      _f(run["overall_unmatched_per_frame"], 2), _f(run["overall_precision"], 2))
    out_console.print(t)
    from rangebench.evaluate.compare import difference_text

    for d in r.get("d50_differences", []):
        out_console.print("D50 difference " + difference_text(d), highlight=False, soft_wrap=True)
    out_console.print(f"wrote {r['figure']}")


def register(app: typer.Typer) -> None:
    @app.command("compare")
    def compare_cmd(
        runs: List[Path] = typer.Argument(..., help="Two or more evaluated run folders (rangebench eval first)."),
        out: Path = typer.Option(..., "--out", help="Figure to write (PNG)."),
        series: List[str] = typer.Option(None, "--series", help="Only these series (avatar, cutout, real); "
                                                                "repeatable. Default: all."),
        title: str = typer.Option("", "--title", help="Figure title (default: the run names)."),
        as_json: bool = JSON_OPTION,
    ):
        """Draw the detection-rate (95% intervals), keypoint and unmatched-detection curves of
        several evaluated runs in one figure, each labelled with its model, precision and tiling."""
        from rangebench.evaluate.compare import compare_runs
        from rangebench.viz.compare_figure import compare_figure

        curves = compare_runs(runs, series or None)
        compare_figure(out, curves, title=title)
        emit(dict(curves, figure=str(out)), as_json, print_result)
