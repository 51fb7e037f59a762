"""`rangebench export`: crops of placed runs' frames as a pose training set (docs/export.md)."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from rangebench.commands._common import JSON_OPTION, emit, out_console, parse_pair


def _height_range(text: str) -> tuple[float, float]:
    return parse_pair(text, "--height-px", "LO,HI in pixels such as 10,120")


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export_cmd(
        runs: List[Path] = typer.Argument(..., help="Placed run folder(s) (rangebench place)."),
        out: Path = typer.Option(..., "--out", help="New dataset folder (must not exist or be empty)."),
        fmt: str = typer.Option("yolo-pose", "--format", help="yolo-pose (ultralytics) | coco (keypoint JSON)."),
        tile: int = typer.Option(320, "--tile", help="Crop side in frame pixels (0: whole frames)."),
        scale: float = typer.Option(1.0, "--scale", help="Output pixels per frame pixel (1: the sweep's 1x)."),
        height_px: str = typer.Option("0,inf", "--height-px", help="LO,HI: make crops around people whose box "
                                                                    "is LO-HI output pixels tall."),
        negatives: float = typer.Option(0.2, "--negatives", help="Images without people: a fraction (< 1) of "
                                                                  "all images, or a number."),
        max_tiles: Optional[int] = typer.Option(None, "--max-tiles", help="At most this many images."),
        frame_stride: int = typer.Option(1, "--frame-stride", help="Use every n-th frame."),
        series: Optional[str] = typer.Option(None, "--series", help="Comma-separated series to export (e.g. "
                                                                    "avatar); crops showing anyone else are dropped."),
        split_by: str = typer.Option("sequence", "--split-by", help="sequence | run: whole units go to val."),
        val_fraction: float = typer.Option(0.2, "--val-fraction", help="Share of the units in val (0: none)."),
        seed: int = typer.Option(0, "--seed", help="Seed of the crop sampling and the split."),
        as_json: bool = JSON_OPTION,
    ):
        """Write crops of the runs' composite frames with their ground-truth boxes and 17
        keypoints as an ultralytics pose dataset (data.yaml) or COCO keypoint JSON."""
        from rangebench.export import ExportConfig, export_runs

        cfg = ExportConfig(format=fmt, tile_px=tile, scale=scale, height_px=_height_range(height_px),
                           negatives=negatives, max_tiles=max_tiles, frame_stride=frame_stride,
                           series=tuple(s.strip() for s in series.split(",") if s.strip()) if series else None,
                           split_by=split_by, val_fraction=val_fraction, seed=seed)
        r = export_runs(runs, out, cfg)

        def show(r):
            c = r["counts"]
            out_console.print(f"{r['out']}: train {c['train']['images']} images ({c['train']['instances']} people, "
                              f"{c['train']['negatives']} without), val {c['val']['images']} images "
                              f"({c['val']['instances']} people, {c['val']['negatives']} without)")
            out_console.print(f"wrote {r.get('data_yaml') or ', '.join(r['coco'])}")

        emit(r, as_json, show)
