"""`rangebench study`: place and evaluate sequence after sequence until the D50 interval is narrow enough."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rangebench.commands._common import JSON_OPTION, emit, out_console, parse_size


def print_result(doc: dict) -> None:
    """One line per step (its window and the pooled estimate), then the stopping reason."""
    c = out_console
    c.print(f"study of the {doc['series']} D50 to +-{doc['target_ci_m']:g} m (at most {doc['max_sequences']} "
            f"sequences), {doc['wall_s']:.0f} s", highlight=False)
    for s in doc["steps"]:
        window = "the whole range" if s["placed_range_m"] is None else \
            f"{s['placed_range_m'][0]:.0f}-{s['placed_range_m'][1]:.0f} m"
        c.print(f"  step {s['step'] + 1}: {s['n_characters']} characters placed over {window}; pooled: {s['text']}",
                highlight=False, markup=False, soft_wrap=True)
    c.print(f"stopped: {doc['stop_reason']}", highlight=False, markup=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    from rangebench.detect.backend import DetectorConfig

    D = DetectorConfig()

    @app.command("study")
    def study_cmd(
        out: Path = typer.Option(..., "--out", help="Study folder to create (one run folder per step inside)."),
        scene: str = typer.Option("park", "--scene", help="A Park scene (name or YAML)."),
        target_ci_m: float = typer.Option(5.0, "--target-ci-m", help="Stop when the D50 interval is within +- this."),
        max_sequences: int = typer.Option(8, "--max-sequences", help="Stop after this many sequences in any case."),
        series: str = typer.Option("avatar", "--series", help="Series whose D50 is measured (avatar, real cutout)."),
        characters: int = typer.Option(10, "--characters", help="Characters per sequence (avatars + cutouts)."),
        cutouts: int = typer.Option(2, "--cutouts", help="How many of them are person cutouts."),
        body: str = typer.Option("anny", "--body", help="Avatar body: anny | mannequin | smplx."),
        seed: int = typer.Option(0, "--seed", help="Seed of the study (step k is placed with seed + k)."),
        size: Optional[str] = typer.Option(None, "--size", help="Render the scene at WxH (e.g. 1920x1080)."),
        stride: int = typer.Option(1, "--stride", help="Evaluate every K-th frame (quick CPU studies)."),
        precision: str = typer.Option(D.precision, "--precision", help="auto | f32 | int8 (OpenVINO)."),
        as_json: bool = JSON_OPTION,
    ):
        """Measure a D50 to a stated precision with the least rendering and sweep: after each
        sequence, place the next one's characters where they narrow the D50/D90 intervals."""
        from rangebench.place import PlaceConfig
        from rangebench.study import StudyOptions, run_study

        place = PlaceConfig(scene=scene, seed=seed, characters=characters, cutouts=cutouts, body=body,
                            size=parse_size(size) if size else None)
        opts = StudyOptions(out=out, place=place, target_ci_m=target_ci_m, max_sequences=max_sequences,
                            series=series, stride=stride, detector=DetectorConfig(precision=precision))
        emit(run_study(opts), as_json, print_result)
