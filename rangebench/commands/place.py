"""`rangebench place`: composite characters onto a scene's footage, with ground truth."""

from __future__ import annotations

import dataclasses
import inspect
import typing
from pathlib import Path
from typing import Callable, Optional

import typer

from rangebench.commands._common import JSON_OPTION, emit, out_console, parse_pair, parse_size
from rangebench.commands._workers import RAY_OPTION, WORKERS_OPTION, workers_from_cli
from rangebench.errors import RangebenchError


def _print_text(r: dict) -> None:
    from rich.table import Table

    c = out_console
    c.print(f"[bold]run[/] {r['run']}  ({r['n_sequences']} sequences, {r['n_frames']} frames, "
            f"{r['n_annotations']} annotations)")
    by_series = r.get("series_counts") or {}
    c.print("characters: " + (", ".join(f"{n} {s}" for s, n in by_series.items()) or
                              f"{r['counts'].get('avatar', 0)} avatar, {r['counts'].get('cutout', 0)} cutout"))
    t = Table(title="characters per distance bin (mean slant range over the sequence)")
    for col in ("bin (m)", "avatar", "cutout", "total"):
        t.add_column(col, justify="right")
    for lab, n in r["per_bin"].items():
        t.add_row(lab, str(n["avatar"]), str(n["cutout"]), str(n["total"]))
    c.print(t)
    fps = r["timings"].get("frames_per_s")
    if fps:
        c.print(f"compositing: {fps:.2f} frames/s")


def parse_range(text: str) -> tuple[float, float]:
    """``"40,80"`` -> (40.0, 80.0); one line naming ``--range-m`` otherwise."""
    return parse_pair(text, "--range-m", "LO,HI metres such as 40,80")


def protocol_option_fields() -> dict[str, list[tuple[str, dataclasses.Field]]]:
    """Option name -> [(protocol, its dataclass field)] over every protocol's options
    (``Protocol.options_type``): the flag ``--<option>`` sets it for each protocol that has
    it. A plugin that does not load adds no flags (place then names its problem)."""
    from rangebench import protocols

    out: dict[str, list[tuple[str, dataclasses.Field]]] = {}
    for name in protocols.names():
        try:
            options_type = protocols.get(name).options_type
        except RangebenchError:
            continue
        for f in dataclasses.fields(options_type) if options_type else ():
            out.setdefault(f.name, []).append((name, f))
    return out


def protocol_options_of(values: dict) -> dict[str, dict]:
    """``PlaceConfig.protocol_options`` of the protocol flags given (None: not given)."""
    out: dict[str, dict] = {}
    for option, owners in protocol_option_fields().items():
        if values.get(option) is not None:
            for proto, _ in owners:
                out.setdefault(proto, {})[option] = values[option]
    return out


def place_config(*, scene, seed, sequences, characters, cutouts, cutout_source, body, size, sequence_length,
                 motions, with_none, range_m, none_share=None, **options):
    """The ``PlaceConfig`` of `rangebench place`'s options (by their parameter names; the
    protocols' options by theirs, others are ignored), as the command builds it
    (``scripts/demo_plan.py`` too). The protocol options given are checked here, before
    any work: one error naming the flag."""
    from rangebench import protocols
    from rangebench.place import PlaceConfig

    cfg = PlaceConfig(scene=scene, seed=seed, sequences=sequences, characters=characters, cutouts=cutouts,
                      cutout_source=cutout_source, body=body, size=parse_size(size) if size else None,
                      sequence_length=sequence_length, motions=str(Path(motions).resolve()) if motions else None,
                      with_none=with_none, range_m=parse_range(range_m) if range_m else None, none_share=none_share,
                      protocol_options=protocol_options_of(options))
    for name in cfg.protocol_options:
        protocols.get(name).options(cfg)
    return cfg


def with_protocol_flags(command: Callable) -> Callable:
    """``command`` (whose ``**options`` receive them) with one ``--<option>`` flag per
    protocol option (``protocol_option_fields``), built from the options dataclasses:
    a new protocol's options become flags without editing this file."""
    sig = inspect.signature(command, eval_str=True)
    params = [p for p in sig.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    taken = {p.name for p in params}
    for option, owners in protocol_option_fields().items():
        if option in taken:
            continue  # a protocol option may not shadow one of place's own
        proto, f = owners[0]
        kind = typing.get_type_hints(type_of(proto)).get(option, str)
        default = f.default if f.default is not dataclasses.MISSING else None
        names = " / ".join(p for p, _ in owners)
        help_ = f"{f.metadata.get('help') or f'{names}: {option}.'} Default {default}."
        params.append(inspect.Parameter(option, inspect.Parameter.KEYWORD_ONLY, annotation=Optional[kind],
                                        default=typer.Option(None, "--" + option.replace("_", "-"), help=help_)))

    def with_flags(**kwargs):
        return command(**kwargs)

    with_flags.__signature__ = inspect.Signature(params)
    with_flags.__annotations__ = {p.name: p.annotation for p in params}
    with_flags.__doc__, with_flags.__name__ = command.__doc__, command.__name__
    return with_flags


def type_of(proto: str) -> type:
    """The options dataclass of the protocol ``proto``."""
    from rangebench import protocols

    return protocols.get(proto).options_type


def register(app: typer.Typer) -> None:
    @app.command("place")
    @with_protocol_flags
    def _cmd(
        scene: str = typer.Option("park", "--scene", help="Scene name (scenes/NAME.yaml) or path to a scene YAML."),
        out: Optional[Path] = typer.Option(None, "--out", help="Run folder (default runs/<scene>_seed<S>[_WxH])."),
        sequences: Optional[int] = typer.Option(None, "--sequences", help="Number of 120-frame sequences (default: the scene's)."),
        characters: int = typer.Option(10, "--characters", help="Characters per sequence (avatars + cutouts)."),
        cutouts: int = typer.Option(2, "--cutouts", help="How many of them are person cutouts (2D billboards)."),
        cutout_source: str = typer.Option("real", "--cutout-source",
                                          help="Cutouts to draw from: real (photos/clips of real people) | rendered | any."),
        body: str = typer.Option("anny", "--body", help="Avatar body: anny | mannequin | smplx."),
        seed: int = typer.Option(0, "--seed", help="Seed of the whole run (placement, motions, noise)."),
        size: Optional[str] = typer.Option(None, "--size", help="Render the scene at WxH (e.g. 960x540) for quick runs."),
        sequence_length: Optional[int] = typer.Option(None, "--sequence-length", help="Frames per sequence (default: the scene's, 120)."),
        workers: int = WORKERS_OPTION, ray: Optional[str] = RAY_OPTION,
        motions: Optional[Path] = typer.Option(None, "--motions", help="Folder of motion files (.npz, .bvh) for the "
                                               "avatars; intents from its intents.json or the file names."),
        with_none: bool = typer.Option(False, "--with-none", help="Also deal 'none' (walking, idling, looking "
                                       "around...: not signalling) to avatars, as an eleventh intent."),
        none_share: Optional[float] = typer.Option(None, "--none-share", help="Park: share of avatars dealt 'none' "
                                                   "(e.g. 0.5 for a false-signal rate; implies --with-none)."),
        range_m: Optional[str] = typer.Option(None, "--range-m", help="Park: place characters only at slant "
                                              "ranges LO,HI metres (e.g. 40,80), stratified over the bins between."),
        as_json: bool = JSON_OPTION,
        **options,
    ):
        """Place avatars and cutouts on a scene's footage (Park protocol; Resort for --scene resort)
        and write the composite clip, ground truth and Rerun recording to a run folder."""
        from rangebench import protocols
        from rangebench.place.run import run_place

        cfg = place_config(scene=scene, seed=seed, sequences=sequences, characters=characters, cutouts=cutouts,
                           cutout_source=cutout_source, body=body, size=size, sequence_length=sequence_length,
                           motions=motions, with_none=with_none, range_m=range_m, none_share=none_share,
                           **options)
        from rangebench.runio import disk_full_is_one_line, runs_root

        with disk_full_is_one_line(out or runs_root()):
            result = run_place(cfg, out, show_progress=True, workers=workers_from_cli(workers, ray),
                               protocol=protocols.for_scene)
        emit(result, as_json, _print_text)
