"""`rangebench telemetry info FILE` and `rangebench telemetry send FILE.tlog --to udpout:HOST:PORT`."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from rangebench.commands._common import JSON_OPTION, emit, err_console, out_console

sub = typer.Typer(help="Drone telemetry: inspect .tlog / DJI .SRT files, send a tlog as live MAVLink.",
                  no_args_is_help=True)


def _print_info(r: dict) -> None:
    c = out_console
    c.print(f"[bold]{r['file']}[/]  ({r['source']})")
    c.print(f"duration {r['duration_s']:.2f} s ({r['start_s']:.2f}-{r['end_s']:.2f} s), "
            f"{r['n_samples']} position samples")
    c.print(f"relative altitude {r['rel_alt_m'][0]:.1f}-{r['rel_alt_m'][1]:.1f} m")
    if r.get("height"):
        c.print(f"height: {r['height']['note']}")
    for k, v in (r.get("user_given") or {}).items():
        c.print(f"[yellow]{k} = {v:g} user-given[/] (used for every sample instead of the file's)")
    srt = r.get("srt")
    if srt:
        c.print(f"subtitles {srt['subtitles']}, time from {srt['time_from']}"
                + (f", {srt['first_date_time']} first" if srt.get("first_date_time") else "")
                + (f"; GPS order: {srt['gps_order']}" if srt.get("gps_order") else ""))
        sk = srt.get("skipped") or {}
        if any(sk.values()):
            c.print(f"[yellow]subtitles skipped:[/] {sk['no_fix']} without a GPS fix (N/A), {sk['damaged']} damaged, "
                    f"{sk['impossible']} with impossible values")
    c.print(f"gimbal attitude: {'yes' if r['has_gimbal'] else 'no'}   height above terrain: "
            f"{'yes' if r['has_terrain_alt'] else 'no'}   bad packets skipped: {r['bad_packets']}")
    bv = r.get("bad_values") or {}
    if bv.get("count"):
        c.print(f"[yellow]{bv['count']} {'subtitle' if r['source'] == 'srt' else 'message'}(s) skipped "
                f"(no fix, damaged or impossible values):[/] " +
                "; ".join(f"{b['message']}.{b['field']} = {b['value']} at {b['t_s']:.3f} s" for b in bv["first"]))
    t = Table("message", "count", "rate (Hz)")
    for k, n in r["messages"].items():
        hz = r["rate_hz"].get(k)
        t.add_row(k, str(n), "—" if hz is None else f"{hz:.2f}")
    c.print(t)
    if r.get("discontinuities"):
        from rangebench.telemetry.log import describe_discontinuity

        c.print(f"[yellow]{len(r['discontinuities'])} discontinuit(ies):[/] " +
                "; ".join(describe_discontinuity(e) for e in r["discontinuities"][:5]))
    if r["gaps"]:
        c.print(f"[yellow]{len(r['gaps'])} gap(s) > 1 s with no position:[/] " +
                ", ".join(f"{a:.2f}-{b:.2f} s" for a, b in r["gaps"]))
    else:
        c.print("no gaps > 1 s")


@sub.command("info")
def info(file: Path = typer.Argument(..., help="A MAVLink .tlog or a DJI .SRT file."),
         time_offset_s: float = typer.Option(0.0, "--time-offset-s", help="Telemetry time of video frame 0."),
         altitude_m: Optional[float] = typer.Option(None, "--altitude-m",
                                                    help="The height flown (m above the ground), used for every "
                                                         "sample instead of the file's (for files without height)."),
         pitch_deg: Optional[float] = typer.Option(None, "--pitch-deg",
                                                   help="The camera pitch (degrees, -90 = straight down), used "
                                                        "instead of the file's gimbal pitch."),
         ground_alt_m: Optional[float] = typer.Option(None, "--ground-alt-m",
                                                      help="The take-off point's altitude above sea level (m), for "
                                                           "SRT files with absolute heights only (default: the "
                                                           "first sample's)."),
         height_source: str = typer.Option("auto", "--height-source",
                                           help="auto | baro | gps | rangefinder (tlog): where heights come from "
                                                "(auto: terrain altitude, else a downward rangefinder that agrees "
                                                "with the barometer, else the barometer)."),
         as_json: bool = JSON_OPTION):
    """Duration, message counts and rates, altitude range, gaps and bad packets of a telemetry file."""
    from rangebench.telemetry import load_telemetry

    log = load_telemetry(file, time_offset_s=time_offset_s, altitude_m=altitude_m, pitch_deg=pitch_deg,
                         ground_alt_m=ground_alt_m, height_source=height_source)
    emit(log.summary(), as_json, _print_info)


@sub.command("send")
def send(file: Path = typer.Argument(..., help="The .tlog to send."),
         to: str = typer.Option("udpout:127.0.0.1:14550", "--to", help="pymavlink connection string to send to."),
         speed: float = typer.Option(1.0, "--speed", help="Playback speed factor (2 = twice as fast)."),
         loss: float = typer.Option(0.0, "--loss", help="Fault injection: drop this fraction of packets."),
         duplicate: float = typer.Option(0.0, "--duplicate", help="Fault injection: send this fraction twice."),
         reorder: float = typer.Option(0.0, "--reorder", help="Fault injection: swap this fraction with the next."),
         garbage_every: int = typer.Option(0, "--garbage-every", help="Fault injection: a garbage datagram every N packets."),
         silence: Optional[str] = typer.Option(None, "--silence", help="Fault injection: START:DURATION seconds (log time) with nothing sent."),
         seed: int = typer.Option(0, "--seed", help="Seed of the fault injection."),
         as_json: bool = JSON_OPTION):
    """Send a tlog's real MAVLink bytes with their original timing (for tests and demos)."""
    from rangebench.errors import RangebenchError
    from rangebench.telemetry.live import FaultPlan, send_tlog

    sil = None
    if silence:
        try:
            a, b = (float(v) for v in silence.split(":"))
            sil = (a, b)
        except ValueError:
            raise RangebenchError(f"--silence: expected START:DURATION in seconds such as 2:3, got {silence!r}") from None
    for name, v in (("--loss", loss), ("--duplicate", duplicate), ("--reorder", reorder)):
        if not 0.0 <= v <= 1.0:
            raise RangebenchError(f"{name}: expected a fraction in [0, 1], got {v}")
    faults = FaultPlan(loss=loss, duplicate=duplicate, reorder=reorder, garbage_every=garbage_every,
                       silence_s=sil, seed=seed)
    with err_console.status(f"sending {file} to {to} at {speed:g}x"):
        r = send_tlog(file, to, speed=speed, faults=faults)
    emit(r, as_json, lambda r: out_console.print(f"sent {r['packets']} packets ({r['bytes']} bytes) to {r['to']} "
                                                 f"in {r['wall_s']:.2f} s"))


def register(app: typer.Typer) -> None:
    app.add_typer(sub, name="telemetry")
