"""MAVLink 2 encoding/decoding and tlog framing on top of pymavlink.

This module (with ``live.py``) is where pymavlink is imported. The ``all`` dialect is
used so that logs from ArduPilot, PX4 and gimbals decode without unknown messages.

A ``.tlog`` is a sequence of records: an 8-byte big-endian unsigned timestamp
(microseconds since the Unix epoch, the time the ground station received the packet)
followed by one raw MAVLink packet (v1 ``0xFE`` or v2 ``0xFD``).
We frame records ourselves (rather than through ``mavutil``) for two reasons: the
timestamp stays an exact integer of microseconds (mavutil turns it into a float of
seconds since 1970, which loses sub-microsecond exactness), and damaged stretches can
be skipped and counted precisely.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import all as dialect

MAGIC_V1 = dialect.PROTOCOL_MARKER_V1  # 0xFE
MAGIC_V2 = dialect.PROTOCOL_MARKER_V2  # 0xFD
SIGNATURE_LEN = 13
GIMBAL_DEVICE_FLAGS_YAW_LOCK = dialect.GIMBAL_DEVICE_FLAGS_YAW_LOCK
GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME = dialect.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME = dialect.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
MAV_SENSOR_ROTATION_PITCH_270 = dialect.MAV_SENSOR_ROTATION_PITCH_270  # rangefinder looking down

# Timestamps outside 1990..2100 cannot be a ground station's clock: used to resync.
_TS_MIN_US = 631152000 * 10**6
_TS_MAX_US = 4102444800 * 10**6


def new_encoder(system_id: int, component_id: int):
    """A pymavlink MAVLink 2 encoder for one (system, component); it numbers packets."""
    mav = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    return mav


def new_decoder(robust: bool = True):
    """A pymavlink parser that reports bad bytes as ``BAD_DATA`` instead of raising."""
    mav = dialect.MAVLink(None)
    mav.robust_parsing = robust
    return mav


def gimbal_yaw_in_earth_frame(flags: int) -> bool:
    """Earth-frame yaw per GIMBAL_DEVICE_FLAGS: YAW_IN_EARTH_FRAME, or the older
    YAW_LOCK when YAW_IN_VEHICLE_FRAME is not set."""
    if flags & GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME:
        return True
    if flags & GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME:
        return False
    return bool(flags & GIMBAL_DEVICE_FLAGS_YAW_LOCK)


def packet_length(buf, i: int) -> int | None:
    """Length of the MAVLink packet starting at ``buf[i]`` from its header, or None when
    ``buf[i]`` is no magic byte or the header is cut off."""
    if i >= len(buf):
        return None
    m = buf[i]
    if m == MAGIC_V2:
        if i + 3 > len(buf):
            return None
        n = 12 + buf[i + 1]
        return n + (SIGNATURE_LEN if buf[i + 2] & dialect.MAVLINK_IFLAG_SIGNED else 0)
    if m == MAGIC_V1:
        if i + 2 > len(buf):
            return None
        return 8 + buf[i + 1]
    return None


@dataclass
class Record:
    """One tlog record: receive time (integer microseconds since 1970) and a message."""

    t_us: int
    msg: object  # a pymavlink MAVLink_message
    offset: int  # byte offset of the record in the file


@dataclass
class Framing:
    """What the framer saw: records, damaged stretches skipped, and a truncated tail."""

    records: list[Record]
    bad_packets: int
    bad_bytes: int
    truncated_at: int | None  # byte offset of a last record cut short, else None


def _ts(buf, i: int) -> int:
    return struct.unpack_from(">Q", buf, i)[0]


def _try_record(dec, buf, i: int, prev_us: int | None):
    """Parse a record at ``i``. Returns (Record, end) or ("truncated", None) or (None, None)."""
    if i + 9 > len(buf):
        return (None, None)
    t_us = _ts(buf, i)
    if not _TS_MIN_US <= t_us <= _TS_MAX_US:
        return (None, None)
    if prev_us is not None and abs(t_us - prev_us) > 86400 * 10**6:
        return (None, None)
    n = packet_length(buf, i + 8)
    if n is None:
        return ("truncated", None) if i + 8 < len(buf) and buf[i + 8] in (MAGIC_V1, MAGIC_V2) else (None, None)
    end = i + 8 + n
    if end > len(buf):
        return ("truncated", None)
    try:
        msg = dec.decode(bytearray(buf[i + 8:end]))
    except dialect.MAVError:
        return (None, None)
    if isinstance(msg, dialect.MAVLink_unknown):
        # An unknown id has no CRC we could check: accept it only when the next record
        # follows right after it (so that random bytes are not taken for a packet).
        if not (end == len(buf) or (end + 9 <= len(buf) and _TS_MIN_US <= _ts(buf, end) <= _TS_MAX_US
                                    and buf[end + 8] in (MAGIC_V1, MAGIC_V2))):
            return (None, None)
    return (Record(t_us, msg, i), end)


def frame_tlog(buf: bytes) -> Framing:
    """Split tlog bytes into records, skipping (and counting) damaged stretches.

    A damaged stretch (garbage between packets, a CRC failure) counts as one bad packet;
    the framer resynchronises on the next position where a plausible timestamp is
    followed by a packet with a valid CRC.
    """
    dec = new_decoder()
    records: list[Record] = []
    bad_packets = bad_bytes = 0
    truncated_at = None
    i, n = 0, len(buf)
    prev_us = None
    while i < n:
        rec, end = _try_record(dec, buf, i, prev_us)
        if isinstance(rec, Record):
            records.append(rec)
            prev_us = rec.t_us
            i = end
            continue
        if rec == "truncated" and not _resync_possible(dec, buf, i + 1, prev_us):
            truncated_at = i
            break
        # Damaged: scan forward for the next good record.
        j = i + 1
        while j < n:
            rec2, _ = _try_record(dec, buf, j, prev_us)
            if isinstance(rec2, Record):
                break
            j += 1
        bad_packets += 1
        bad_bytes += j - i
        i = j
    return Framing(records, bad_packets, bad_bytes, truncated_at)


def _resync_possible(dec, buf, start: int, prev_us) -> bool:
    """Whether any good record starts at or after ``start`` (then a cut-short record is
    damage in the middle, not the end of a truncated file)."""
    for j in range(start, len(buf)):
        rec, _ = _try_record(dec, buf, j, prev_us)
        if isinstance(rec, Record):
            return True
    return False


def tlog_record(t_us: int, packet: bytes) -> bytes:
    """One tlog record: 8-byte big-endian microsecond timestamp + packet bytes."""
    return struct.pack(">Q", int(t_us)) + bytes(packet)


@dataclass
class PacketScan:
    """Packets found in one buffer of raw MAVLink bytes (e.g. a UDP datagram)."""

    messages: list
    bad_stretches: int = 0  # runs of unparsable bytes skipped
    bad_bytes: int = 0
    crc_failures: int = 0  # well-framed packets of a known type whose checksum failed


def scan_packets(dec, buf, *, final: bool = True) -> tuple[PacketScan, int]:
    """Every MAVLink packet of a known message id with a valid checksum in ``buf`` (all
    else is garbage); returns the scan and the number of bytes consumed. Unlike a stream parser, a failed packet is re-scanned from the byte after
    its magic, so garbage holding a stray magic byte cannot swallow the real packet that
    follows it. With ``final=False`` (a byte stream) a packet cut off at the end of
    ``buf`` is left unconsumed for the next call; with ``final=True`` (a datagram) it
    is bad data."""
    out = PacketScan([])
    i, n = 0, len(buf)
    bad_start = None
    while i < n:
        is_magic = buf[i] in (MAGIC_V1, MAGIC_V2)
        ln = packet_length(buf, i)
        if is_magic and not final and (ln is None or i + ln > n):
            break  # wait for the rest of this packet
        ok = False
        if ln is not None and i + ln <= n:
            try:
                msg = dec.decode(bytearray(buf[i:i + ln]))
                # An unknown id has no checksum we could verify: random bytes, not a packet.
                ok = not isinstance(msg, dialect.MAVLink_unknown)
            except dialect.MAVError as e:
                if "CRC" in str(e):
                    out.crc_failures += 1
        if ok:
            if bad_start is not None:
                out.bad_stretches += 1
                out.bad_bytes += i - bad_start
                bad_start = None
            out.messages.append(msg)
            i += ln
        else:
            if bad_start is None:
                bad_start = i
            i += 1
    if bad_start is not None:
        out.bad_stretches += 1
        out.bad_bytes += i - bad_start
    return out, i
