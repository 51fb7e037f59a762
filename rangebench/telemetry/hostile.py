"""Hostile-but-valid telemetry for fuzz tests and ``scripts/fuzz_telemetry.py``.

A MAVLink mutation decodes a packet of a real log, sets some of its fields to values no
vehicle sends (inf, NaN, the limits of the field's integer type, 1e38) and packs it
again through pymavlink (``mavlink.py``), so its checksum is valid and only the values
are hostile. An SRT mutation replaces numbers of a valid DJI subtitle file with such
values or damages its structure; ``dialect_srt`` writes subtitles mixed from every DJI
dialect (``SRT_DIALECTS``) with hostile values (N/A, 1e999, garbage), lost brackets and
time lines, CRLF, a BOM and a cut end. All mutations are driven by a seeded
``numpy.random.Generator``: a case number reproduces its input.
"""

from __future__ import annotations

import math

import numpy as np

from rangebench.telemetry import mavlink as mv

FLOATS = (math.inf, -math.inf, math.nan, 1e38, -1e38, 3.4e38, 1e-45, -0.0, 1e9, -1e9, 7.0)
INT_RANGES = {"int8_t": (-2**7, 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-2**15, 2**15 - 1),
              "uint16_t": (0, 2**16 - 1), "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
              "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1)}
TARGET_TYPES = ("GLOBAL_POSITION_INT", "ATTITUDE", "GIMBAL_DEVICE_ATTITUDE_STATUS", "ALTITUDE", "SYSTEM_TIME",
                "DISTANCE_SENSOR")


def hostile_value(ftype: str, rng: np.random.Generator):
    """A value of MAVLink field type ``ftype`` that a vehicle would not send."""
    if ftype in ("float", "double"):
        return float(FLOATS[int(rng.integers(len(FLOATS)))])
    lo, hi = INT_RANGES.get(ftype, (0, 255))
    choice = int(rng.integers(5))
    return [lo, hi, 0, hi // 2, int(rng.integers(lo, hi, endpoint=True, dtype=np.int64) if hi < 2**63 else hi)][choice]


def mutate_message(msg, rng: np.random.Generator, n_fields: int = 1):
    """Set ``n_fields`` random fields of a decoded message to hostile values (in place)."""
    names = list(msg.fieldnames)
    types = dict(zip(msg.fieldnames, msg.fieldtypes))
    lengths = dict(zip(msg.ordered_fieldnames, msg.array_lengths))
    for _ in range(n_fields):
        name = names[int(rng.integers(len(names)))]
        if types[name] == "char":
            continue
        n = lengths.get(name, 0)
        if n:
            setattr(msg, name, [hostile_value(types[name], rng) for _ in range(n)])
        else:
            setattr(msg, name, hostile_value(types[name], rng))
    return msg


def repack(msg) -> bytes:
    """The packet bytes of ``msg`` with its own source ids and sequence number and a valid
    checksum (MAVLink 2)."""
    enc = mv.new_encoder(msg.get_srcSystem(), msg.get_srcComponent())
    enc.seq = msg.get_seq()
    return bytes(msg.pack(enc, force_mavlink1=False))


def mutate_tlog(buf: bytes, rng: np.random.Generator, max_messages: int = 3) -> bytes:
    """A copy of tlog bytes where up to ``max_messages`` packets of the message types a
    reader uses carry hostile values, re-packed with valid checksums."""
    fr = mv.frame_tlog(buf)
    targets = [k for k, r in enumerate(fr.records) if r.msg.get_type() in TARGET_TYPES]
    if not targets:
        return buf
    chosen = set(int(k) for k in rng.choice(targets, size=min(len(targets), int(rng.integers(1, max_messages + 1))),
                                            replace=False))
    out = bytearray()
    for k, r in enumerate(fr.records):
        if k in chosen:
            m = mv.new_decoder().decode(bytearray(r.msg.get_msgbuf()))
            pkt = repack(mutate_message(m, rng, int(rng.integers(1, 4))))
        else:
            pkt = bytes(r.msg.get_msgbuf())
        out += mv.tlog_record(r.t_us, pkt)
    return bytes(out)


SRT_NUMBERS = ("1e999", "-1e999", "1e308", "-0", "0", "999999999999999999999999999999", "91", "-181", "1e-400",
               "360.5", "4294967296", "00000000000000000000000000000000000001", "1.7976931348623157e308")


def mutate_srt(text: str, rng: np.random.Generator) -> str:
    """A hostile variant of SRT text: numbers replaced by extreme ones, digits of a time
    line blown up, lines dropped or duplicated, bytes inserted."""
    import re

    kind = int(rng.integers(5))
    if kind <= 1:  # replace some numbers
        nums = list(re.finditer(r"[-+]?\d+(?:\.\d+)?", text))
        if not nums:
            return text
        picks = sorted(set(int(k) for k in rng.integers(0, len(nums), size=int(rng.integers(1, 4)))), reverse=True)
        for k in picks:
            m = nums[k]
            text = text[:m.start()] + SRT_NUMBERS[int(rng.integers(len(SRT_NUMBERS)))] + text[m.end():]
        return text
    lines = text.split("\n")
    if kind == 2 and lines:  # drop a line
        del lines[int(rng.integers(len(lines)))]
    elif kind == 3 and lines:  # duplicate a line
        k = int(rng.integers(len(lines)))
        lines.insert(k, lines[k])
    else:  # insert random printable junk
        k = int(rng.integers(len(lines) + 1))
        junk = "".join(chr(int(c)) for c in rng.integers(32, 127, size=int(rng.integers(1, 40))))
        lines.insert(k, junk)
    return "\n".join(lines)


# ----------------------------------------------------------------------------- DJI dialects

# One subtitle body per DJI dialect (``srt.py``), with {lat} {lon} {h} {pitch} {yaw} {k} slots.
SRT_DIALECTS = (
    '<font size="28">FrameCnt: {k}, DiffTime: 33ms\n2024-05-11 09:14:10.{ms}\n[iso: 100] [focal_len: 24.00] '
    '[latitude: {lat}] [longitude: {lon}] [rel_alt: {h} abs_alt: 413.9] [gb_yaw: {yaw} gb_pitch: {pitch} '
    'gb_roll: 0.0] </font>',
    '<font size="36">FrameCnt : {k}, DiffTime : 16ms\n2020-04-02 15:19:58,{ms},764\n[iso : 120] [focal_len : 240] '
    '[latitude : {lat}] [longtitude : {lon}] [altitude: {h}] </font>',
    '<font size="36">SrtCnt : {k}, DiffTime : 33ms\n[latitude: {lat}] [longitude: {lon}] [altitude: {h}] </font>',
    '2022.06.21 16:06:{s}\nGPS({lat},{lon},0.0M) BAROMETER:{h}M',
    'HOME({lon},{lat}) 2017.8.5 14:11:{s}\nGPS({lon},{lat},16) Hb:{h} Hs:{h}\nISO:100 TV:60 EV: 0 IR:F2.8',
    'HOME({lon},{lat}) 2018.08.19 08:00:{s}\nGPS({lon},{lat},11) BAROMETER:{h}\nISO:100 Shutter:60 EV: Fnum:2.2',
    'F/5.6, SS 400, ISO 100, EV 0, GPS ({lon}, {lat}, 15), HOME ({lon}, {lat}, -57.98m), D 698.70m, H {h}m, '
    'H.S 0.00m/s, V.S n/a, F.PRY (2.7°, -7.0°, {yaw}°), G.PRY ({pitch}°, 0.0°, {yaw}°)',
    'F/2.8, SS 30.15, ISO 260, EV -1.7, GPS ({lon}, {lat}, 17), D 221.21m, H {h}m, H.S n/a, V.S n/a',
)
SRT_HOSTILE_VALUES = ("N/A", "n/a", "1e999", "-1e999", "nan", "inf", "", "9" * 400, "0", "-0", "91", "-181",
                      "1.2.3", "12abc", "°", "1e-400", "4294967296", "1/0")


def _srt_time(t_s: float) -> str:
    ms = int(round(t_s * 1000))
    return f"{ms // 3_600_000:02d}:{ms // 60_000 % 60:02d}:{ms // 1000 % 60:02d},{ms % 1000:03d}"


def _srt_value(rng: np.random.Generator, good: str, p_hostile: float) -> str:
    return SRT_HOSTILE_VALUES[int(rng.integers(len(SRT_HOSTILE_VALUES)))] if rng.random() < p_hostile else good


def dialect_srt(rng: np.random.Generator, n: int | None = None) -> str:
    """An SRT text of ``n`` subtitles, each in a dialect drawn at random (mixed formats
    in one file), some values hostile (N/A, 1e999, garbage), some brackets or time lines
    missing, CRLF or a BOM now and then, and sometimes cut short."""
    n = int(rng.integers(1, 30)) if n is None else n
    p_hostile = float(rng.choice([0.0, 0.05, 0.3]))
    one_dialect = rng.random() < 0.5
    d0 = int(rng.integers(len(SRT_DIALECTS)))
    dt = float(rng.choice([1 / 30, 1 / 60, 1.0]))
    blocks = []
    for k in range(n):
        body = SRT_DIALECTS[d0 if one_dialect else int(rng.integers(len(SRT_DIALECTS)))]
        vals = {"lat": f"{36.6 + 1e-5 * k:.6f}", "lon": f"{-6.1 - 1e-5 * k:.6f}", "h": f"{20 + 0.1 * k:.2f}",
                "pitch": "-45.0", "yaw": "110.4", "k": str(k + 1), "ms": f"{(33 * k) % 1000:03d}",
                "s": f"{(17 + k) % 60:02d}"}
        body = body.format(**{key: _srt_value(rng, v, p_hostile) for key, v in vals.items()})
        if rng.random() < p_hostile:  # a bracket or parenthesis lost
            body = body.replace(str(rng.choice(["[", "]", "(", ")", "<font", ":"])), "", 1)
        t = max(0.0, k * dt + (float(rng.normal(0, 2)) if rng.random() < p_hostile / 3 else 0.0))
        time_line = "" if rng.random() < p_hostile / 3 else f"{_srt_time(t)} --> {_srt_time(t + dt)}\n"
        blocks.append(f"{k + 1}\n{time_line}{body}\n")
    text = "\n".join(blocks)
    if rng.random() < 0.2:
        text = text.replace("\n", "\r\n")
    if rng.random() < 0.1:
        text = "\ufeff" + text
    if rng.random() < 0.2:
        text = text[:int(rng.integers(1, len(text) + 1))]
    return text
