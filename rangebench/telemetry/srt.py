"""DJI ``.SRT`` subtitle telemetry, in the dialects DJI firmware writes.

DJI drones write one subtitle per video frame (or per second on older models). Fields
are read wherever they stand in a subtitle (``srt_fields.py``); the dialects:

- ``[latitude: 47.1] [longitude: 8.1] [rel_alt: 40.0 abs_alt: 450.0]`` (Mavic 3, Mini 3/4,
  Air 2S) with ``[focal_len: 24.00]``, ``FrameCnt: 12, DiffTime: 33ms`` and a date-time
  line; spaced ``[latitude : 47.1]``, misspelt ``[longtitude : 8.1]`` and ``SrtCnt : 12``
  (Mavic 2, Air 2);
- ``[altitude: 213.98]`` (Mavic 2 Pro/Zoom, Air 2): above sea level;
- ``HOME(149.02,-20.25) 2017.08.05 14:11:51`` + ``GPS(149.02,-20.25,16) BAROMETER:1.9``
  (Mavic Pro, Phantom 3/4), ``Hb:1.9 Hs:1.9`` in older firmware (``Hb`` barometric);
- ``GPS(36.6146,-6.1120,0.0M) BAROMETER:0.3M`` (Matrice 300): latitude first, units;
- ``F/2.8, SS 1000, ISO 100, EV 0, GPS (8.54, 47.37, 19), D 12.3m, H 40.0m, H.S 0.0m/s``
  (Mavic Mini, Phantom 4 Pro), with ``HOME (..)``, ``F.PRY (-8.9°, 2.9°, -75.0°)`` and
  ``G.PRY (-27.3°, 0.0°, -76.0°)`` (aircraft and gimbal pitch, roll, yaw; Phantom 4 RTK);
- ``[gb_yaw: 90 gb_pitch: -45 gb_roll: 0]`` gimbal angles, ``[drone_yaw: ..]``;
- files without time lines (``2017.08.05 14:11:51,393,525`` date-time lines only).

Height: ``rel_alt``, ``H``, ``Hb``, ``BAROMETER`` and ``Hs`` are above the take-off
point; ``abs_alt`` and ``altitude`` above sea level. A subtitle with only an absolute
height gets height = altitude - ground altitude (``ground_alt_m``, else the first such
subtitle's altitude), and the log's ``height`` says which was done. Longitude and
latitude in ``GPS(a, b, ..)`` are told apart by range (|value| > 90 is a longitude) in any
GPS or HOME record of the file written in the same style; where no value decides, a
third value with a unit (``0.0M``) marks the latitude-first Matrice style, else DJI's
longitude-first order.

Records without a fix (``N/A``, latitude = longitude = 0), damaged records (a value that
is no number, a field missing, the cut end of a file) and records with an impossible
value (inf, latitude 200) are skipped, counted and named in ``bad_values``; time going
back and jumps no aircraft can make are reported in ``discontinuities``.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from rangebench import camera
from rangebench.errors import file_error
from rangebench.telemetry import srt_fields as sf
from rangebench.telemetry.log import GAP_S, MAX_ABS_ALT_M, BadValues, TelemetryLog, jumps, monotone_times, rates
from rangebench.types import TelemetrySample

_LAT_KEYS = ("latitude", "lat")
_LON_KEYS = ("longitude", "longtitude", "lon", "lng")
RELATIVE_HEIGHTS = ("rel_alt", "h", "hb", "barometer", "hs")  # above the take-off point
ABSOLUTE_HEIGHTS = ("abs_alt", "altitude")  # above sea level
_ANGLE = (-360.0, 360.0)
_RANGES = {"lat": (-90.0, 90.0), "lon": (-180.0, 180.0), "height": (-MAX_ABS_ALT_M, MAX_ABS_ALT_M),
           "angle": _ANGLE, "framecnt": (0, 1e9), "srtcnt": (0, 1e9), "focal_len": (0.0, 1e5)}


class Skip(Exception):
    """A subtitle that gives no sample: ``kind`` no_fix | damaged | impossible."""

    def __init__(self, kind: str, field: str, value):
        super().__init__(kind)
        self.kind, self.field, self.value = kind, field, value


@dataclass
class _Fields:
    """What a usable subtitle gives, before the height reference is applied."""

    index: int
    t_s: float
    lat_deg: float
    lon_deg: float
    height_kind: str  # relative | absolute | user
    height_field: str
    height_m: float
    gimbal_deg: tuple | None  # (pitch, roll, yaw or None)
    aircraft_deg: tuple  # (pitch, roll, yaw or None)
    frame: int
    focal_len_mm: float | None


def _check(name: str, v, kind: str = "") -> float:
    """``v`` as a float when it is a finite number in the range of ``kind`` (see
    ``_RANGES``), else ``Skip`` naming field ``name``."""
    if v == sf.NO_FIX:
        raise Skip("no_fix", name, v)
    if v == sf.DAMAGED:
        raise Skip("damaged", name, v)
    lo, hi = _RANGES[kind or name]
    if not (math.isfinite(v) and lo <= v <= hi):
        raise Skip("impossible", name, v)
    return float(v)


def _first_key(rec: sf.Record, keys) -> tuple[str, object] | None:
    for k in keys:
        if k in rec.keys:
            return k, rec.keys[k]
    return None


# ----------------------------------------------------------------------------- file-level decisions

def gps_style(rec: sf.Record) -> str:
    """'unit' for ``GPS(a, b, 0.0M)`` (a height with a unit: the Matrice style), else 'plain'."""
    units = rec.tuple_units.get("gps", [])
    return "unit" if len(units) >= 3 and units[2] in ("m", "M") else "plain"


def gps_order(recs: list[sf.Record]) -> dict[str, tuple[bool, str]]:
    """Per GPS style of the file (``gps_style``): (longitude first?, why), decided by
    range in any GPS or HOME record of that style, else by the style's own order."""
    out = {}
    for style in sorted({gps_style(r) for r in recs if "gps" in r.tuples}):
        group = [r for r in recs if "gps" in r.tuples and gps_style(r) == style]
        out[style] = _order_by_range(group) or (
            (False, "latitude first: GPS(lat, lon, altitude with a unit) as the Matrice series writes it")
            if style == "unit" else
            (True, "longitude first: DJI's GPS(lon, lat, ..) order (no value of the file decides it by range)"))
    return out


def _order_by_range(recs: list[sf.Record]) -> tuple[bool, str] | None:
    for r in recs:
        for name in ("gps", "home"):
            t = r.tuples.get(name, [])
            a, b = (t + [None, None])[:2]
            if isinstance(a, float) and isinstance(b, float) and math.isfinite(a) and math.isfinite(b):
                if abs(a) > 90 >= abs(b):
                    return True, f"longitude first: {name.upper()} of subtitle {r.index} starts with {a:g}"
                if abs(b) > 90 >= abs(a):
                    return False, f"latitude first: {name.upper()} of subtitle {r.index} ends with {b:g}"
    return None


def time_base(recs: list[sf.Record]) -> str:
    """'time lines' when any subtitle has one, else 'date-time lines' (times are then
    seconds since the first date-time), else ''."""
    if any(r.t_s is not None or r.time_damaged for r in recs):
        return "time lines"
    if any(r.date_time is not None for r in recs):
        return "date-time lines"
    return ""


def _record_time(rec: sf.Record, base: str, t0) -> float:
    if base == "time lines":
        if rec.time_damaged:
            raise Skip("impossible", "time", rec.time_damaged)
        if rec.t_s is None:
            raise Skip("damaged", "time", "missing")
        return rec.t_s
    if rec.date_time is None:
        raise Skip("damaged", "date-time", "missing")
    return (rec.date_time - t0).total_seconds()


# ----------------------------------------------------------------------------- one subtitle

def _position(rec: sf.Record, orders: dict) -> tuple[float, float]:
    lat, lon = _first_key(rec, _LAT_KEYS), _first_key(rec, _LON_KEYS)
    if lat is not None and lon is not None:
        out = _check(lat[0], lat[1], "lat"), _check(lon[0], lon[1], "lon")
    elif "gps" in rec.tuples:
        g = rec.tuples["gps"]
        if len(g) < 2:
            raise Skip("damaged", "GPS", ",".join(str(v) for v in g))
        a, b = g[0], g[1]
        lat_v, lon_v = (b, a) if orders[gps_style(rec)][0] else (a, b)
        out = _check("GPS", lat_v, "lat"), _check("GPS", lon_v, "lon")
    elif lat is not None or lon is not None:
        raise Skip("damaged", "longitude" if lat is not None else "latitude", "missing")
    else:
        raise Skip("damaged", "latitude/longitude", "missing")
    if out == (0.0, 0.0):  # DJI writes 0, 0 before the first fix
        raise Skip("no_fix", "latitude/longitude", "0, 0")
    return out


def _height(rec: sf.Record) -> tuple[str, str, float]:
    """(kind, field, value): the first relative height with a number, else the first
    absolute one; ``Skip`` when the subtitle has none."""
    seen = None
    for kind, keys in (("relative", RELATIVE_HEIGHTS), ("absolute", ABSOLUTE_HEIGHTS)):
        for k in keys:
            if k in rec.keys:
                v = rec.keys[k]
                if isinstance(v, float):
                    return kind, k, _check(k, v, "height")
                seen = seen or (k, v)
    if seen is not None:
        _check(seen[0], seen[1], "height")
    raise Skip("damaged", "height", "missing")


def _angles(rec: sf.Record, tuple_name: str, prefix: str) -> tuple | None:
    """(pitch, roll, yaw or None) degrees from ``G.PRY``/``F.PRY`` or ``gb_*``/``drone_*``."""
    t = rec.tuples.get(tuple_name)
    if t is not None:
        if len(t) < 3:
            raise Skip("damaged", tuple_name.upper(), ",".join(str(v) for v in t))
        return tuple(_check(tuple_name.upper(), v, "angle") for v in t[:3])
    keys = {a: rec.keys.get(f"{prefix}_{a}") for a in ("pitch", "roll", "yaw")}
    if all(v is None for v in keys.values()):
        return None
    pitch, roll, yaw = (None if v is None else _check(f"{prefix}_{a}", v, "angle") for a, v in keys.items())
    return (pitch, roll or 0.0, yaw)


def _fields(rec: sf.Record, t_s: float, orders: dict, altitude_m: float | None) -> _Fields:
    lat, lon = _position(rec, orders)
    kind, hfield, h = ("user", "altitude_m", altitude_m) if altitude_m is not None else _height(rec)
    gimbal = _angles(rec, "g.pry", "gb")
    if gimbal is not None and gimbal[0] is None:
        gimbal = None  # a gimbal yaw or roll without its pitch does not point the camera
    aircraft = _angles(rec, "f.pry", "drone") or (None, None, None)
    frame = _first_key(rec, ("framecnt", "srtcnt"))
    focal = rec.keys.get("focal_len")
    return _Fields(rec.index, t_s, lat, lon, kind, hfield, h, gimbal, aircraft,
                   int(_check(frame[0], frame[1])) if frame is not None else rec.index,
                   None if focal is None else _check("focal_len", focal))


def sample_of(f: _Fields, ground_alt_m: float) -> TelemetrySample:
    """The sample of a subtitle; an absolute height is taken relative to ``ground_alt_m``."""
    h = f.height_m - ground_alt_m if f.height_kind == "absolute" else f.height_m
    a_pitch, a_roll, a_yaw = f.aircraft_deg
    g_yaw = f.gimbal_deg[2] if f.gimbal_deg is not None else None
    yaw_deg = a_yaw if a_yaw is not None else (g_yaw if g_yaw is not None else 0.0)
    gq, earth = None, True
    if f.gimbal_deg is not None:
        pitch, roll, yaw = f.gimbal_deg
        earth = yaw is not None  # without a gimbal yaw the camera looks along the aircraft's heading
        R = camera.euler_to_R(math.radians(roll), math.radians(pitch), math.radians(yaw or 0.0))
        gq = tuple(float(v) for v in camera.R_to_quat(R))
    return TelemetrySample(t_s=f.t_s, lat_deg=f.lat_deg, lon_deg=f.lon_deg, rel_alt_m=h,
                           roll_rad=math.radians(a_roll or 0.0), pitch_rad=math.radians(a_pitch or 0.0),
                           yaw_rad=math.radians(yaw_deg), gimbal_q_wxyz=gq, gimbal_yaw_in_earth_frame=earth)


# ----------------------------------------------------------------------------- the file

def _refuse_when_missing(path, recs: list[sf.Record], base: str, altitude_m: float | None) -> None:
    """One line when the file as a whole lacks time, position or (without
    ``altitude_m``) height: no subtitle has it at all."""
    if not base:
        raise file_error(path, "subtitle 1: no 'HH:MM:SS,mmm --> HH:MM:SS,mmm' time line (nor a date-time "
                               "line such as 2023-06-10 12:00:00.123 in any subtitle)")
    where = f"subtitle {recs[0].index}" + (f" (t={recs[0].t_s:.3f} s)" if recs[0].t_s is not None else "")
    if not any(_first_key(r, _LAT_KEYS + _LON_KEYS) or "gps" in r.tuples for r in recs):
        raise file_error(path, f"{where}: no latitude/longitude (expected '[latitude: ..] [longitude: ..]' or "
                               f"'GPS(lon, lat, alt)'; no subtitle of the file has one)")
    if altitude_m is None and not any(k in r.keys for r in recs for k in RELATIVE_HEIGHTS + ABSOLUTE_HEIGHTS):
        raise file_error(path, f"{where}: no height (expected 'rel_alt: ..', 'altitude: ..', 'BAROMETER: ..', "
                               f"'Hb: ..' or 'H ..m'; no subtitle of the file has one): give the height flown "
                               f"as altitude_m (--altitude-m)")


def _no_samples_error(path, skips: Counter, bad: BadValues):
    n = sum(skips.values())
    if skips["impossible"] == n:
        return file_error(path, f"no usable subtitles: all {n} had impossible values (first: {bad.describe_first()})")
    parts = [f"{skips[k]} {what}" for k, what in (("no_fix", "without a GPS fix"), ("damaged", "damaged"),
                                                  ("impossible", "with impossible values")) if skips[k]]
    return file_error(path, f"no usable subtitles: all {n} were skipped ({', '.join(parts)}; first: "
                            f"{bad.describe_first()})")


def _read_fields(recs, base, orders, altitude_m, bad: BadValues, skips: Counter) -> list[_Fields]:
    t0 = min((r.date_time for r in recs if r.date_time is not None), default=None)
    out = []
    for r in recs:
        t_s = r.t_s if r.t_s is not None else 0.0
        try:
            if r.cut:
                raise Skip("damaged", "end of file", "cut short")
            t_s = _record_time(r, base, t0)
            out.append(_fields(r, t_s, orders, altitude_m))
        except Skip as s:
            skips[s.kind] += 1
            bad.note(f"subtitle {r.index}", s.field, s.value, t_s)
    return out


def _in_time_order(fields: list[_Fields]) -> tuple[list[_Fields], list[dict]]:
    keep, events = monotone_times([f.t_s for f in fields], restart_within_s=GAP_S)
    for e in events:
        e["subtitle"] = fields[e.pop("index")].index
    return [f for f, k in zip(fields, keep) if k], events


def _height_reference(fields: list[_Fields], ground_alt_m: float | None) -> tuple[float, dict]:
    """The ground altitude absolute heights are taken from, and what the log says of it."""
    kinds = Counter(f.height_kind for f in fields)
    names = sorted({f.height_field for f in fields})
    if kinds.get("user"):
        return 0.0, {"kind": "user-given", "fields": names, "note": "height user-given (altitude_m), not from the file"}
    if not kinds.get("absolute"):
        unused = "" if ground_alt_m is None else "; ground_alt_m not used (the file's heights are relative)"
        return 0.0, {"kind": "relative", "fields": names,
                     "note": f"height above the take-off point ({', '.join(names)}){unused}"}
    first = next(f for f in fields if f.height_kind == "absolute")
    if ground_alt_m is not None:
        ground, src = float(ground_alt_m), "ground_alt_m (user-given)"
    else:
        ground, src = first.height_m, f"the first subtitle's altitude (subtitle {first.index})"
    kind = "mixed" if kinds.get("relative") else "absolute"
    abs_names = sorted({f.height_field for f in fields if f.height_kind == "absolute"})
    note = (f"{', '.join(abs_names)} is above sea level: height = {', '.join(abs_names)} - {ground:.2f} m, "
            f"{src}")
    if kind == "mixed":
        note += f"; other subtitles above the take-off point ({', '.join(sorted(set(names) - set(abs_names)))})"
    return ground, {"kind": kind, "fields": names, "ground_alt_m": ground, "ground_from": src, "note": note}


def _kind_changes(fields: list[_Fields]) -> list[dict]:
    """Where the height field changes within a file (two recordings in one file)."""
    return [{"kind": "height_source_change", "t_s": b.t_s, "from_t_s": a.t_s, "subtitle": b.index,
             "from": a.height_field, "to": b.height_field}
            for a, b in zip(fields, fields[1:]) if a.height_field != b.height_field]


def parse_srt(text: str, path: str | Path = "telemetry.SRT", *, altitude_m: float | None = None,
              ground_alt_m: float | None = None) -> TelemetryLog:
    """Parse DJI SRT text into a ``TelemetryLog`` (see the module docstring).

    One ``RangebenchError`` naming the file when no subtitle has a time, a position or
    (unless ``altitude_m`` is given: the height flown, used for every sample) a height,
    or when every subtitle was skipped; ``ground_alt_m``: the take-off point's altitude
    above sea level, for files with absolute heights only."""
    text = text.lstrip("\ufeff").replace("\r\n", "\n").replace("\r", "\n")
    blocks = sf.split_blocks(text.strip("\n"))
    if not blocks:
        raise file_error(path, "no subtitles in the SRT file")
    recs = [sf.read_block(b, i) for i, b in enumerate(blocks, 1)]
    recs[-1].cut = not text.endswith("\n") and len(recs) > 1 and sf.looks_cut(blocks[-1])
    base = time_base(recs)
    _refuse_when_missing(path, recs, base, altitude_m)
    orders = gps_order(recs)
    bad, skips = BadValues(), Counter()
    fields = _read_fields(recs, base, orders, altitude_m, bad, skips)
    if not fields:
        raise _no_samples_error(path, skips, bad)
    fields, time_events = _in_time_order(fields)
    ground, height = _height_reference(fields, ground_alt_m)
    given = {"ground_alt_m": ground} if ground_alt_m is not None and "ground_alt_m" in height else {}
    samples = [sample_of(f, ground) for f in fields]
    disc = sorted(time_events + _kind_changes(fields) + jumps(samples, [f.index for f in fields], "subtitle"),
                  key=lambda e: e["t_s"])
    info = {"time_from": base, "gps_order": "; ".join(why for _, why in orders.values()) or None,
            "subtitles": len(recs), "skipped": {k: skips[k] for k in ("no_fix", "damaged", "impossible")}}
    if base == "date-time lines":
        info["first_date_time"] = min(r.date_time for r in recs if r.date_time is not None).isoformat(sep=" ")
    return TelemetryLog(samples, path=Path(path), messages={"SRT": len(samples)},
                        rate_hz=rates({"SRT": [s.t_s for s in samples]}), source="srt",
                        frame_numbers=[f.frame for f in fields], focal_len_mm=[f.focal_len_mm for f in fields],
                        bad_values=bad.to_dict(), height=height, discontinuities=disc, srt=info,
                        user_given=given)


def read_srt(path: str | Path, *, altitude_m: float | None = None, ground_alt_m: float | None = None) -> TelemetryLog:
    """Read a DJI ``.SRT`` file (see ``parse_srt``)."""
    path = Path(path)
    if not path.is_file():
        raise file_error(path, "no such telemetry file")
    return parse_srt(_srt_text(path), path, altitude_m=altitude_m, ground_alt_m=ground_alt_m)


def _srt_text(path: Path) -> str:
    """The file as text: UTF-8 (with or without a byte-order mark), or UTF-16 when it starts
    with a UTF-16 byte-order mark (subtitle editors on Windows save that way)."""
    data = path.read_bytes()
    encoding = "utf-16" if data[:2] in (b"\xff\xfe", b"\xfe\xff") else "utf-8-sig"
    try:
        return data.decode(encoding, errors="strict")
    except UnicodeDecodeError:
        what = "UTF-16 text (its byte-order mark says so)" if encoding == "utf-16" else "UTF-8 or UTF-16 text"
        raise file_error(path, f"not a text subtitle file (.SRT): it is not {what}") from None
