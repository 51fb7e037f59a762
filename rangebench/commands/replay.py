"""`rangebench replay`: replay an evaluated run in step with live (or logged) MAVLink telemetry."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rangebench.commands._common import JSON_OPTION, emit, out_console
from rangebench.errors import RangebenchError


def _print(r: dict) -> None:
    c = out_console
    f = r["frames"]
    c.print(f"replay of {r['run']} from {r['telemetry']}: {r['end_reason']}")
    skipped = f", not swept by eval's --stride {f['not_evaluated']}" if f.get("not_evaluated") else ""
    c.print(f"frames placed {f['placed']}/{f['total']} (in gaps {f['in_gap']}, before the stream "
            f"{f['before_stream']}, after it {f['after_stream']}, not reached {f['not_reached']}{skipped})")
    c.print("received: " + ", ".join(f"{k} {v}" for k, v in r["received"].items()))
    c.print("dropped: " + ", ".join(f"{k} {v}" for k, v in r["dropped"].items()))
    if r["bad_values"]["count"]:
        c.print(f"skipped {r['bad_values']['count']} message(s) with impossible values, first: " +
                "; ".join(f"{b['message']}.{b['field']} = {b['value']} at {b['t_s']:.3f} s"
                          for b in r["bad_values"]["first"]))
    h = r.get("height") or {}
    if h:
        rf = h.get("rangefinder") or {}
        c.print(f"height: {h['rule']}" + (f"; rangefinder {rf.get('in_range', 0)} in range, "
                                          f"{rf.get('no_return', 0)} no-return (not used)" if any(rf.values()) else ""))
    for k, v in (r.get("user_given") or {}).items():
        c.print(f"{k} = {v:g} user-given (used for every frame instead of the stream's)")
    c.print("link: " + (" | ".join(f"{x['wall_s']:.1f} s {x['from']}->{x['to']}" for x in r["link_changes"]) or "-"))
    m = r["metrics"]
    if m["per_bin"]:
        c.print("live distance  n  detected  rate")
        for b in m["per_bin"]:
            c.print(f"{b['bin']:>10} m {b['n']:>4} {b['detected']:>8}  {b['detection_rate']:.2f}")
    c.print(f"wrote {Path(r['run']) / 'replay.json'}")


def register(app: typer.Typer) -> None:
    @app.command("replay")
    def _cmd(
        run: Optional[Path] = typer.Option(None, "--run", help="Run folder (default: the latest under runs/)."),
        telemetry: str = typer.Option("udpin:127.0.0.1:14550", "--telemetry",
                                      help="udpin:HOST:PORT, tcp:HOST:PORT, a serial device, or a .tlog file."),
        rerun: Optional[str] = typer.Option(None, "--rerun", help="'spawn' a viewer or 'save' PATH (.rrd)."),
        rerun_path: Optional[Path] = typer.Argument(None, help="Where --rerun save writes (default RUN/replay.rrd)."),
        until_s: Optional[float] = typer.Option(None, "--until-s", help="Stop after this many seconds."),
        speed: float = typer.Option(1.0, "--speed", help="Playback speed of a .tlog source."),
        time_offset_s: float = typer.Option(0.0, "--time-offset-s",
                                            help="Telemetry time (s, sender clock) of the run's clip time 0."),
        idle_end_s: float = typer.Option(10.0, "--idle-end-s", help="End when no telemetry arrived for this long."),
        first_packet_timeout_s: float = typer.Option(30.0, "--wait-s", help="Give up when nothing arrives for this long."),
        bins: str = typer.Option("10m", "--bins", help="Distance bins: '10m' or edges such as 0,25,50,100."),
        baud: int = typer.Option(57600, "--baud", help="Serial baud rate."),
        tiling: str = typer.Option("uniform", "--tiling", help="uniform: replay the run's detections.json | adaptive: "
                                                               "sweep each frame with tiles laid out from the live "
                                                               "pose (docs/eval.md)."),
        adaptive_goal: str = typer.Option("speed", "--adaptive-goal", help="With --tiling adaptive: speed | range."),
        max_range_m: Optional[float] = typer.Option(None, "--max-range-m",
                                                    help="With --tiling adaptive: rows beyond this range not swept."),
        altitude_m: Optional[float] = typer.Option(None, "--altitude-m",
                                                   help="The height flown (m above the ground), used for every "
                                                        "frame instead of the stream's."),
        pitch_deg: Optional[float] = typer.Option(None, "--pitch-deg",
                                                  help="The camera pitch (degrees, -90 = straight down), used "
                                                       "instead of the stream's gimbal pitch."),
        height_source: str = typer.Option("auto", "--height-source",
                                          help="auto | baro | gps | rangefinder: where heights come from (auto: "
                                               "terrain altitude, else a downward rangefinder that agrees with the "
                                               "barometer, else the barometer)."),
        as_json: bool = JSON_OPTION,
    ):
        """Replay a run's frames in step with live MAVLink: live pose, live distances, rolling
        detection rate by distance; writes replay.json."""
        from rangebench import protocols
        from rangebench.commands.eval_ import tiling_config
        from rangebench.replay import ReplayConfig, replay
        from rangebench.runio import latest_run

        run_dir = run or latest_run()
        if run_dir is None:
            raise RangebenchError("--run: no run folder given and none found under runs/ (run `rangebench place` first)")
        if rerun_path is not None and rerun != "save":
            raise RangebenchError(f"unexpected argument {rerun_path}: a PATH only follows --rerun save")
        if rerun == "save" and rerun_path is None:
            rerun_path = Path(run_dir) / "replay.rrd"
        cfg = ReplayConfig(telemetry=telemetry, speed=speed, time_offset_s=time_offset_s, until_s=until_s,
                           idle_end_s=idle_end_s, first_packet_timeout_s=first_packet_timeout_s, bins=bins,
                           rerun=rerun, rerun_path=rerun_path, baud=baud,
                           tiling=tiling_config(tiling, adaptive_goal, max_range_m), altitude_m=altitude_m,
                           pitch_deg=pitch_deg, height_source=height_source)
        emit(replay(run_dir, cfg, protocols.get), as_json, _print)
