"""Hostile-but-valid telemetry for fuzz tests and ``scripts/fuzz_telemetry.py``.

A MAVLink mutation decodes a packet of a real log, sets some of its fields to values no
vehicle sends (inf, NaN, the limits of the field's integer type, 1e38) and packs it
again through pymavlink (``mavlink.py``), so its checksum is valid and only the values
are hostile. An SRT mutation replaces numbers of a valid DJI subtitle file with such
values or damages its structure. All mutations are driven by a seeded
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
