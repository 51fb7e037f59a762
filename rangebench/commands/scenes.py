"""`rangebench scenes list|render|info`."""

from __future__ import annotations

from pathlib import Path

import typer

from rangebench.commands._common import JSON_OPTION, emit, out_console, parse_size
from rangebench.commands._workers import RAY_OPTION, WORKERS_OPTION, workers_from_cli

sub = typer.Typer(help="Drone scenes: list them, render procedural footage (cached under footage/NAME/).",
                  no_args_is_help=True)


@sub.command("list")
def list_cmd(as_json: bool = JSON_OPTION,
             out: Path = typer.Option(None, "--out", help="Footage root to look in (default footage/).")):
    """Show the scenes in scenes/*.yaml and whether their footage is rendered."""
    from rangebench.scenes import list_scenes

    items = list_scenes(root=out)

    def text(r):
        for s in r["scenes"]:
            if s.get("error"):
                out_console.print(f"[red]{s['name']:<14}[/red] broken config: {s['error']}", highlight=False)
                continue
            if s["kind"] == "user":
                state = "clip found" if s["rendered"] else "clip missing"
            else:
                state = "rendered" if s["rendered"] else "not rendered"
            extra = ", ".join(f"{x['size'][0]}x{x['size'][1]}x{x['n_frames']}" for x in s["renders"])
            out_console.print(f"{s['name']:<14} {s['kind']:<11} {state:<13} {s['folder']}"
                              + (f"  (cached: {extra})" if extra else ""), highlight=False)

    emit({"scenes": items}, as_json, text)


@sub.command("render")
def render_cmd(name: str = typer.Argument(..., help="Scene name (scenes/NAME.yaml) or a config path."),
               size: str = typer.Option(None, "--size", help="Render size WxH, e.g. 960x540 (default: config, 3840x2160)."),
               frames: int = typer.Option(None, "--frames", min=1, help="Frames to render (default: n_sequences x sequence_length)."),
               sequences: int = typer.Option(None, "--sequences", min=1,
                                             help="Render this many sequences instead (the paper's Park clip: 63)."),
               out: Path = typer.Option(None, "--out", help="Footage root (default footage/); writes OUT/NAME/KEY/."),
               force: bool = typer.Option(False, "--force", help="Render again even when cached."),
               workers: int = WORKERS_OPTION, ray: str = RAY_OPTION,
               as_json: bool = JSON_OPTION):
    """Render (or re-render) a procedural scene; a cached render is reused unless --force."""
    from rangebench.errors import RangebenchError
    from rangebench.scenes import load_scene_config, open_scene

    cfg = load_scene_config(name)
    if cfg.kind != "procedural":
        raise RangebenchError(f"scene {cfg.name} is user footage ({cfg.user.clip}); there is nothing to render")
    wh = parse_size(size) if size else None
    if sequences is not None:
        if frames is not None:
            raise RangebenchError("give --frames or --sequences, not both")
        frames = sequences * cfg.sequence_length
    from rangebench.runio import disk_full_is_one_line
    from rangebench.scenes.footage import footage_root

    # a sharded render keeps its finished frame ranges (docs/scale-out.md); a serial one starts again
    with disk_full_is_one_line(out or footage_root(), resumes=workers > 1 or ray is not None):
        foot = open_scene(cfg, size=wh, frames=frames, force=force, root=out, progress=True,
                          workers=workers_from_cli(workers, ray))
    res = foot.info()
    res["timings"] = foot.meta.get("timings", {})
    res["cached"] = not foot.rendered_now

    def text(r):
        t = r["timings"]
        how = "cached" if r["cached"] else f"rendered in {t.get('total_s', 0):.1f} s ({t.get('frames_per_s') or 0:.2f} frames/s)"
        out_console.print(f"{r['name']}: {r['n_frames']} frames {r['size'][0]}x{r['size'][1]} @ {r['fps']:g} fps, {how}\n"
                          f"  clip   {r['clip']}\n  tlog   {r['tlog']}\n  folder {r['folder']}", highlight=False)

    emit(res, as_json, text)


@sub.command("info")
def info_cmd(name: str = typer.Argument(..., help="Scene name or config path."),
             size: str = typer.Option(None, "--size", help="The render size to describe (procedural)."),
             frames: int = typer.Option(None, "--frames", min=1, help="The render length to describe (procedural)."),
             out: Path = typer.Option(None, "--out", help="Footage root (default footage/)."),
             as_json: bool = JSON_OPTION):
    """Describe a scene's footage without rendering: size, frames, altitude, classes;
    for user footage this runs the checks (clip, telemetry coverage, mask size)."""
    from rangebench.scenes import open_scene

    foot = open_scene(name, size=parse_size(size) if size else None, frames=frames, render=False, root=out,
                      progress=False)
    res = {**foot.info(), "ground_classes": foot.ground_classes, "allowed_classes": list(foot.allowed_classes),
           "color_stats": foot.color_stats()}
    emit(res, as_json)


def register(app: typer.Typer) -> None:
    app.add_typer(sub, name="scenes")
