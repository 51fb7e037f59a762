"""DJI ``.SRT`` subtitle telemetry.

DJI drones write one subtitle per video frame (or per second on older models). Known
styles, all accepted:

- ``[latitude: 47.123456] [longitude: 8.123456] [rel_alt: 40.000 abs_alt: 450.000]``
  (Mavic 3, Mini 3/4, Air 2S), with ``[focal_len: 24.00]``, ``FrameCnt: 12``; the key may
  be spelt ``longtitude`` (Mini 2, Air 2) and spaced ``[latitude : 47.1]``;
- ``GPS(8.123456,47.123456,19) BAROMETER:40.5`` (Phantom 4, Mavic Pro): longitude
  first, height from ``BAROMETER``; ``HOME(...)`` is ignored;
- ``[altitude: 40.0]`` where there is no ``rel_alt``;
- ``F/2.8, SS 1000, ISO 100, EV 0, GPS (8.5417, 47.3769, 19), D 12.3m, H 40.0m, H.S 0.0m/s``
  (Mavic Mini, Spark): height from ``H``.
Gimbal angles (``gb_yaw``/``gb_pitch``/``gb_roll``, degrees, earth frame), when present,
become the gimbal quaternion. ``t_s`` is the subtitle start time.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from rangebench import camera
from rangebench.errors import file_error
from rangebench.telemetry.log import MAX_ABS_ALT_M, BadValues, TelemetryLog, rates
from rangebench.types import TelemetrySample

_TIME = re.compile(r"(\d+):(\d+):(\d+)[,.](\d+)\s*-->\s*(\d+):(\d+):(\d+)[,.](\d+)")
_NUM = r"[-+]?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?"
_KV = re.compile(r"([A-Za-z_]+)\s*:\s*(" + _NUM + r")")
_GPS = re.compile(r"GPS\s*\(\s*(" + _NUM + r")\s*,\s*(" + _NUM + r")\s*(?:,\s*(" + _NUM + r"))?\s*\)")
_TAG = re.compile(r"<[^>]+>")
_H = re.compile(r"(?:^|[\s,])H\s+(" + _NUM + r")\s*m\b")  # Mavic Mini style "H 40.0m"

_LAT_KEYS = ("latitude", "lat")
_LON_KEYS = ("longitude", "longtitude", "lon", "lng")
_ALT_KEYS = ("rel_alt", "barometer", "altitude", "h")


def _first(kv: dict, keys):
    for k in keys:
        if k in kv:
            return kv[k]
    return None


_MAX_T_S = 1e7  # ~115 days: no subtitle of a flight starts later
_RANGES = {"lat": (-90.0, 90.0), "lon": (-180.0, 180.0), "alt": (-MAX_ABS_ALT_M, MAX_ABS_ALT_M),
           "gb_pitch": (-360.0, 360.0), "gb_roll": (-360.0, 360.0), "gb_yaw": (-360.0, 360.0),
           "drone_yaw": (-360.0, 360.0), "framecnt": (0, 1e9), "focal_len": (0.0, 1e5)}


def _subtitle_time_s(m) -> float | None:
    """Start time of a subtitle from its time-line match, None when no flight could have it."""
    h, mi, s, ms = (int(v) for v in m.groups()[:4])
    if h * 3600 + mi * 60 + s > _MAX_T_S:
        return None
    return h * 3600 + mi * 60 + s + ms / 10 ** len(m.group(4))


def _number(v: str) -> float:
    try:
        return float(v)
    except OverflowError:  # float() of a decimal string gives inf rather than raising; kept for safety
        return math.inf


def _bad_field(values: dict) -> tuple[str, float] | None:
    """The first value outside what a DJI drone can write (see ``_RANGES``)."""
    for k, v in values.items():
        lo, hi = _RANGES[k]
        if v is not None and not (math.isfinite(v) and lo <= v <= hi):
            return (k, v)
    return None


def parse_srt(text: str, path: str | Path = "telemetry.SRT") -> TelemetryLog:
    """Parse DJI SRT text into a ``TelemetryLog``. One ``RangebenchError`` naming the file
    and the subtitle when a block lacks time, position or height; a subtitle with an
    impossible value (inf, NaN, latitude 200, FrameCnt 1e999) is skipped and counted in
    ``bad_values``, and an error names the first when no subtitle is left."""
    blocks = [b for b in re.split(r"\r?\n\s*\r?\n", text.strip()) if b.strip()]
    samples, frames, focal = [], [], []
    bad = BadValues()
    for bi, block in enumerate(blocks, 1):
        m = _TIME.search(block)
        if m is None:
            raise file_error(path, f"subtitle {bi}: no 'HH:MM:SS,mmm --> HH:MM:SS,mmm' time line")
        t_s = _subtitle_time_s(m)
        if t_s is None:
            bad.note(f"subtitle {bi}", "time", m.group(0)[:40], 0.0)
            continue
        body = _TAG.sub(" ", block[m.end():])
        kv = {k.lower(): _number(v) for k, v in _KV.findall(body)}
        lat, lon = _first(kv, _LAT_KEYS), _first(kv, _LON_KEYS)
        g = _GPS.search(body)
        alt = _first(kv, _ALT_KEYS)
        if alt is None and (hm := _H.search(body)):
            alt = _number(hm.group(1))
        if (lat is None or lon is None) and g:
            lon, lat = _number(g.group(1)), _number(g.group(2))
        if lat is None or lon is None:
            raise file_error(path, f"subtitle {bi} (t={t_s:.3f} s): no latitude/longitude (expected "
                                   f"'[latitude: ..] [longitude: ..]' or 'GPS(lon, lat, alt)')")
        if alt is None:
            raise file_error(path, f"subtitle {bi} (t={t_s:.3f} s): no height (expected 'rel_alt: ..', "
                                   f"'altitude: ..' or 'BAROMETER: ..')")
        vals = {"lat": lat, "lon": lon, "alt": alt, **{k: kv.get(k) for k in
                ("gb_pitch", "gb_roll", "gb_yaw", "drone_yaw", "framecnt", "focal_len")}}
        if (b := _bad_field(vals)) is not None:
            bad.note(f"subtitle {bi}", b[0], b[1], t_s)
            continue
        gq = None
        if "gb_pitch" in kv:
            R = camera.euler_to_R(math.radians(kv.get("gb_roll", 0.0)), math.radians(kv["gb_pitch"]),
                               math.radians(kv.get("gb_yaw", 0.0)))
            gq = tuple(float(v) for v in camera.R_to_quat(R))
        samples.append(TelemetrySample(t_s=t_s, lat_deg=lat, lon_deg=lon, rel_alt_m=alt, gimbal_q_wxyz=gq,
                                       yaw_rad=math.radians(kv.get("drone_yaw", kv.get("gb_yaw", 0.0)))))
        frames.append(int(kv["framecnt"]) if "framecnt" in kv else bi)
        focal.append(kv.get("focal_len"))
    if not samples:
        if bad.count:
            raise file_error(path, f"no usable subtitles: all {bad.count} had impossible values "
                                   f"(first: {bad.describe_first()})")
        raise file_error(path, "no subtitles in the SRT file")
    times = [s.t_s for s in samples]
    return TelemetryLog(samples, path=Path(path), messages={"SRT": len(samples)}, rate_hz=rates({"SRT": times}),
                        source="srt", frame_numbers=frames, focal_len_mm=focal, bad_values=bad.to_dict())


def read_srt(path: str | Path) -> TelemetryLog:
    """Read a DJI ``.SRT`` file (see ``parse_srt``)."""
    path = Path(path)
    if not path.is_file():
        raise file_error(path, "no such telemetry file")
    try:
        text = path.read_text(encoding="utf-8-sig", errors="strict")
    except UnicodeDecodeError:
        raise file_error(path, "not a text subtitle file (.SRT): it is not UTF-8 text") from None
    return parse_srt(text, path)
