"""`rangebench geometry`: pixel -> ground distances and a frame's footprint (flight planning)."""

from __future__ import annotations

import math

import numpy as np
import typer
from rich.table import Table

from rangebench.commands._common import JSON_OPTION, emit, out_console, parse_size
from rangebench.errors import RangebenchError


def _check_pose_args(alt_m: float, pitch_deg: float, roll_deg: float, person_height_m: float) -> None:
    """One line for a value the ground geometry cannot use (NaN fails every check)."""
    if not 0 < alt_m <= 50_000:
        raise RangebenchError(f"--alt: expected a height above ground in (0, 50000] m, got {alt_m}")
    if not -90.0 <= pitch_deg < 0.0:
        raise RangebenchError(f"--pitch: expected a gimbal pitch below the horizon, -90 <= pitch < 0 degrees "
                              f"(-90 = straight down), got {pitch_deg}")
    if not -90.0 <= roll_deg <= 90.0:
        raise RangebenchError(f"--roll: expected -90..90 degrees, got {roll_deg}")
    if not 0 < person_height_m <= 10:
        raise RangebenchError(f"--person-height: expected (0, 10] m, got {person_height_m}")


def geometry_report(width_px: int, height_px: int, *, hfov_deg: float | None, dfov_deg: float | None,
                    alt_m: float, pitch_deg: float, roll_deg: float = 0.0, pixel: tuple[float, float] | None = None,
                    person_height_m: float = 1.75, max_range_m: float = 200.0) -> dict:
    """Everything `rangebench geometry` prints, as a dict (camera heading north)."""
    from rangebench import camera

    _check_pose_args(alt_m, pitch_deg, roll_deg, person_height_m)
    try:
        cam = camera.intrinsics(width_px, height_px, hfov_deg=hfov_deg, dfov_deg=dfov_deg)
    except ValueError as e:
        raise RangebenchError(f"--hfov/--dfov: {e}") from None
    pose = camera.camera_pose([0.0, 0.0, alt_m], roll_rad=math.radians(roll_deg), pitch_rad=math.radians(pitch_deg))
    out: dict = {"size": [width_px, height_px], "hfov_deg": cam.hfov_deg, "vfov_deg": cam.vfov_deg,
                 "dfov_deg": camera.dfov_from_hfov(cam.hfov_deg, width_px, height_px), "fx_px": cam.fx,
                 "alt_m": alt_m, "pitch_deg": pitch_deg, "roll_deg": roll_deg, "person_height_m": person_height_m}
    if pixel is not None:
        u, v = pixel
        if not (0 <= u <= width_px and 0 <= v <= height_px):
            raise RangebenchError(f"--pixel: {u},{v} is outside the {width_px}x{height_px} image")
        hit = camera.pixel_to_ground(cam, pose, [[u, v]])
        if not hit.hit[0]:
            out.update(pixel=[u, v], hits_ground=False, slant_range_m=None, ground_range_m=None,
                       ground_xy_m=None, person_height_px=None)
        else:
            p = hit.point_m[0]
            out.update(pixel=[u, v], hits_ground=True, slant_range_m=float(hit.slant_range_m[0]),
                       ground_range_m=float(hit.ground_range_m[0]), ground_xy_m=[float(p[0]), float(p[1])],
                       person_height_px=float(camera.person_height_px(cam, pose, p[None], person_height_m)[0]))
        return out
    cx = width_px / 2
    edges = {"bottom": height_px - 0.5, "centre": height_px / 2, "top": 0.5}
    footprint = {}
    for name, v in edges.items():
        hit = camera.pixel_to_ground(cam, pose, [[cx, v]])
        footprint[name] = ({"ground_range_m": float(hit.ground_range_m[0]), "slant_range_m": float(hit.slant_range_m[0])}
                           if hit.hit[0] else {"ground_range_m": None, "slant_range_m": None})
    out["footprint"] = footprint
    rows = []
    for s in np.arange(10.0, max_range_m + 1e-9, 10.0):
        g = camera.ground_point_at_slant_range(pose, float(s))
        if g is None:
            rows.append({"slant_range_m": float(s), "ground_range_m": None, "person_height_px": None, "in_view": False})
            continue
        pr = camera.project(cam, pose, g[None])
        h = camera.person_height_px(cam, pose, g[None], person_height_m)[0]
        rows.append({"slant_range_m": float(s), "ground_range_m": float(math.hypot(g[0], g[1])),
                     "person_height_px": float(h) if np.isfinite(h) else None, "in_view": bool(pr.in_image[0])})
    out["person_height_table"] = rows
    return out


def _fmt(v, unit="", digits=1):
    return "—" if v is None else f"{v:.{digits}f}{unit}"


def _print_text(r: dict) -> None:
    c = out_console
    c.print(f"[bold]Camera[/] {r['size'][0]}x{r['size'][1]}  HFOV {r['hfov_deg']:.1f}°  VFOV {r['vfov_deg']:.1f}°  "
            f"DFOV {r['dfov_deg']:.1f}°  fx {r['fx_px']:.0f} px")
    c.print(f"[bold]Drone[/]  {r['alt_m']:.1f} m above ground, gimbal pitch {r['pitch_deg']:.1f}°, heading north")
    if "pixel" in r:
        u, v = r["pixel"]
        if not r["hits_ground"]:
            c.print(f"Pixel ({u:g}, {v:g}) looks above the horizon: its ray never reaches the ground.")
            return
        e, n = r["ground_xy_m"]
        c.print(f"Pixel ({u:g}, {v:g}) → ground point {e:+.2f} m east, {n:+.2f} m north of the point under the drone")
        c.print(f"  slant range  {r['slant_range_m']:.2f} m\n  ground range {r['ground_range_m']:.2f} m")
        c.print(f"  a {r['person_height_m']:.2f} m person there is {r['person_height_px']:.1f} px tall")
        return
    t = Table(title="Frame footprint (centre column)", title_justify="left")
    for col in ("edge", "ground range", "slant range"):
        t.add_column(col, justify="right")
    for name, v in r["footprint"].items():
        t.add_row(name, _fmt(v["ground_range_m"], " m"), _fmt(v["slant_range_m"], " m") if v["slant_range_m"] else "misses ground")
    c.print(t)
    t = Table(title=f"Height of a {r['person_height_m']:.2f} m person by slant range (straight ahead)", title_justify="left")
    for col in ("slant range", "ground range", "person height", "in frame"):
        t.add_column(col, justify="right")
    for row in r["person_height_table"]:
        t.add_row(_fmt(row["slant_range_m"], " m", 0), _fmt(row["ground_range_m"], " m"),
                  _fmt(row["person_height_px"], " px"), "yes" if row["in_view"] else "no")
    c.print(t)
    c.print("Detectors like COCO yolo11n-pose lose people below ~90-100 px height; tile upsampling moves that limit.")


def register(app: typer.Typer) -> None:
    @app.command("geometry")
    def geometry(
        size: str = typer.Option("3840x2160", "--size", help="Image size WIDTHxHEIGHT."),
        hfov: float = typer.Option(None, "--hfov", help="Horizontal field of view, degrees."),
        dfov: float = typer.Option(None, "--dfov", help="Diagonal field of view, degrees (as drone makers quote it)."),
        alt: float = typer.Option(..., "--alt", help="Camera height above ground, metres."),
        pitch: float = typer.Option(-45.0, "--pitch", help="Gimbal pitch, degrees (-90 = straight down)."),
        roll: float = typer.Option(0.0, "--roll", help="Gimbal roll, degrees."),
        pixel: str = typer.Option(None, "--pixel", help="Pixel X,Y to cast onto the ground."),
        person_height: float = typer.Option(1.75, "--person-height", help="Person height, metres."),
        as_json: bool = JSON_OPTION,
    ):
        """Distances on the ground from camera geometry: one pixel, or the frame's footprint."""
        w, h = parse_size(size)
        if hfov is None and dfov is None:
            raise RangebenchError("give the field of view: --hfov DEG or --dfov DEG")
        if hfov is not None and dfov is not None:
            raise RangebenchError("give only one of --hfov and --dfov")
        px = None
        if pixel is not None:
            try:
                px = tuple(float(v) for v in pixel.split(","))
                if len(px) != 2:
                    raise ValueError
            except ValueError:
                raise RangebenchError(f"--pixel: expected X,Y such as 1920,1080, got {pixel!r}") from None
        r = geometry_report(w, h, hfov_deg=hfov, dfov_deg=dfov, alt_m=alt, pitch_deg=pitch, roll_deg=roll,
                            pixel=px, person_height_m=person_height)
        emit(r, as_json, _print_text)
