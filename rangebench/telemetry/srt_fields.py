"""One DJI subtitle's fields, in every dialect DJI firmware writes (see ``srt.py``).

A subtitle is read into a ``Record``: its time (the ``HH:MM:SS,mmm --> ...`` line) or
date-time line, and every field that says where the drone is, how high, and where the
aircraft and gimbal point. Values stay as written until ``srt.py`` decides what they
mean: a number (units ``m``/``M``/``°``/``ms`` dropped), ``NO_FIX`` (``N/A``, ``n/a``),
or ``DAMAGED`` (something that is no number).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from datetime import datetime

NO_FIX = "N/A"  # the drone had no value (no GPS fix yet): DJI writes N/A or n/a
DAMAGED = "damaged"  # a value that is no number at all

TIME_LINE = re.compile(r"(\d+):(\d+):(\d+)[,.](\d+)\s*-->\s*(\d+):(\d+):(\d+)[,.](\d+)")
# 2023-06-10 12:00:00.123 | 2019-09-27 10:28:08,438,904 | 2017.8.5 14:11:51 | 2022.06.21 16:06:17
DATE_TIME = re.compile(r"(?<!\d)(\d{4})[-./](\d{1,2})[-./](\d{1,2})[ T]+(\d{1,2}):(\d{2}):(\d{2})(?:[.,](\d{1,6}))?")
_TAG = re.compile(r"<[^>]*>")
_VAL = r"[^\s\[\](),;<>]+"
_KV = re.compile(r"(?<![A-Za-z0-9_.])([A-Za-z][A-Za-z0-9_]*)\s*:\s*(" + _VAL + ")")
_TUPLE = re.compile(r"(?<![A-Za-z])(GPS|HOME|G\.PRY|F\.PRY)\s*\(([^()\n]*)\)", re.IGNORECASE)
_H_SPACED = re.compile(r"(?:^|[\s,])H\s+(" + _VAL + ")")  # "H 40.0m" (Mavic Mini, Phantom 4)
_NUMBER = re.compile(r"([-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?)\s*(m|M|ms|m/s|°|deg)?")
_NO_FIX_WORDS = {"n/a", "na", "none", "null", "-", "--"}
_SPECIAL = {"nan": math.nan, "inf": math.inf, "+inf": math.inf, "-inf": -math.inf, "infinity": math.inf,
            "-infinity": -math.inf}
MAX_T_S = 1e7  # ~115 days: no subtitle of a flight starts later
# keys whose values the reader uses (the others, iso, shutter, ct, ..., stay as written)
USED_KEYS = frozenset({"latitude", "lat", "longitude", "longtitude", "lon", "lng", "rel_alt", "abs_alt", "altitude",
                       "h", "hb", "hs", "barometer", "gb_pitch", "gb_roll", "gb_yaw", "drone_pitch", "drone_roll",
                       "drone_yaw", "framecnt", "srtcnt", "focal_len"})


@dataclass
class Record:
    """What one subtitle says. ``index``: its place in the file (1-based)."""

    index: int
    t_s: float | None = None  # from the time line
    time_damaged: str | None = None  # a time line no flight could have (named in bad_values)
    date_time: datetime | None = None
    keys: dict = field(default_factory=dict)  # lower-case key -> value (float | NO_FIX | DAMAGED; USED_KEYS only)
    tuples: dict = field(default_factory=dict)  # "gps" / "home" / "g.pry" / "f.pry" -> [value, ...]
    tuple_units: dict = field(default_factory=dict)  # same keys -> [unit or '', ...]
    cut: bool = False  # the file ends inside this subtitle


def value(token: str) -> float | str:
    """A written value as a float (its unit dropped), ``NO_FIX`` or ``DAMAGED``."""
    v, _ = value_and_unit(token)
    return v


def value_and_unit(token: str) -> tuple[float | str, str]:
    t = token.strip()
    if t.lower() in _NO_FIX_WORDS:
        return NO_FIX, ""
    if t.lower() in _SPECIAL:
        return _SPECIAL[t.lower()], ""
    m = _NUMBER.fullmatch(t)
    if m is None:
        return DAMAGED, ""
    return float(m.group(1)), m.group(2) or ""  # float() of a long decimal gives inf, never raises


def _time_s(m) -> float | None:
    """Start time of a subtitle from its time-line match, None when no flight could have it."""
    h, mi, s, frac = m.group(1), m.group(2), m.group(3), m.group(4)
    if max(len(h), len(mi), len(s)) > 9 or len(frac) > 9:  # int() of thousands of digits raises
        return None
    whole = int(h) * 3600 + int(mi) * 60 + int(s)
    if whole > MAX_T_S:
        return None
    return whole + int(frac) / 10 ** len(frac)


def _date_time(m) -> datetime | None:
    y, mo, d, h, mi, s = (int(v) for v in m.groups()[:6])
    frac = m.group(7) or ""
    # DJI writes "ss,mmm,uuu" (milliseconds, then microseconds): the first group is the fraction
    us = int(round(int(frac) / 10 ** len(frac) * 1e6)) if frac else 0
    try:
        return datetime(y, mo, d, h, mi, min(s, 59), min(us, 999_999))
    except ValueError:
        return None


def read_block(block: str, index: int) -> Record:
    """The fields of one subtitle's text (number line, time line, body)."""
    rec = Record(index)
    body = block
    m = TIME_LINE.search(block)
    if m is not None:
        rec.t_s = _time_s(m)
        if rec.t_s is None:
            rec.time_damaged = m.group(0)[:40]
        body = block[m.end():]
    body = _TAG.sub(" ", body)
    if (dm := DATE_TIME.search(body)) is not None:
        rec.date_time = _date_time(dm)
        body = body[:dm.start()] + " " + body[dm.end():]
    for name, inner in _TUPLE.findall(body):
        parts = [value_and_unit(p) for p in inner.split(",")]
        rec.tuples.setdefault(name.lower(), [p[0] for p in parts])
        rec.tuple_units.setdefault(name.lower(), [p[1] for p in parts])
    body = _TUPLE.sub(" ", body)
    for k, v in _KV.findall(body):
        k = k.lower()
        if k in USED_KEYS and k not in rec.keys:
            rec.keys[k] = value(v)
    if "h" not in rec.keys and (hm := _H_SPACED.search(body)) is not None:
        rec.keys["h"] = value(hm.group(1))
    return rec


def looks_cut(block: str) -> bool:
    """Whether the last subtitle of a file that does not end with a line break was cut
    short: a bracket, parenthesis or ``<font>`` tag left open."""
    return (block.count("[") > block.count("]") or block.count("(") > block.count(")")
            or block.lower().count("<font") > block.lower().count("</font>"))


def split_blocks(text: str) -> list[str]:
    """Subtitles of an SRT text: blank-line separated blocks, a block holding two time
    lines (a lost blank line) split in two."""
    out = []
    for b in re.split(r"\n[ \t]*\n", text):
        if not b.strip():
            continue
        starts = [m.start() for m in TIME_LINE.finditer(b)]
        if len(starts) <= 1:
            out.append(b)
            continue
        cuts = [0] + starts[1:] + [len(b)]
        out.extend(b[a:c] for a, c in zip(cuts, cuts[1:]) if b[a:c].strip())
    return out
