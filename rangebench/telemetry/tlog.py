"""Write and read MAVLink ``.tlog`` files (real MAVLink 2 bytes through pymavlink).

Messages: HEARTBEAT (1 Hz), SYSTEM_TIME, GLOBAL_POSITION_INT (lat/lon degE7,
relative_alt mm, hdg cdeg), ATTITUDE (float32 rad), GIMBAL_DEVICE_ATTITUDE_STATUS
(float32 quaternion, flags YAW_IN_EARTH_FRAME|YAW_LOCK or YAW_IN_VEHICLE_FRAME) from
the gimbal component, ALTITUDE (altitude_terrain, float32 m) when a sample has
``terrain_alt_m``; the reader also takes height above terrain from a downward
DISTANCE_SENSOR.

Quantisation: MAVLink stores lat/lon as integers of 1e-7 deg (~1.1 cm), relative
altitude as integer mm, angles and quaternions as float32, and tlog timestamps as
integer microseconds. A writer of synthetic telemetry should render from exactly what a
round trip gives: ``quantize_sample`` returns it (``read_tlog(write_tlog(p, [s])).samples
[0] == quantize_sample(s)``), or simply read the written log back and use
``poses_for_frames`` on it.

Time base: the first record of a written log is a HEARTBEAT at ``t0_unix_s``
(``t_s = 0``); every sample's messages carry the record timestamp
``t0_unix_s + t_s`` (microseconds) and ``time_boot_ms = round(t_s * 1000) +
boot_offset_ms``. ``read_tlog`` returns ``t_s`` = record timestamp minus the first
record's timestamp, so a written ``t_s`` comes back exactly (to the microsecond).
"""

from __future__ import annotations

import logging
import math
from collections import defaultdict
from pathlib import Path
from typing import Sequence

import numpy as np

from rangebench import camera
from rangebench.errors import file_error
from rangebench.runio import atomic_path
from rangebench.telemetry import mavlink as mv
from rangebench.telemetry.log import (
    BAD_EXAMPLES,
    GAP_S,
    TelemetryLog,
    describe_discontinuity,
    jumps,
    monotone_times,
    rates,
)
from rangebench.telemetry.streams import StreamSet, height_rule
from rangebench.types import TelemetrySample

log = logging.getLogger(__name__)

DEFAULT_T0_UNIX_S = 1_700_000_000.0  # 2023-11-14: a fixed clock so written logs are reproducible
MAV_TYPE_QUADROTOR = 2
MAV_TYPE_GIMBAL = 26
MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4


def _f32(x: float) -> float:
    return float(np.float32(x))


def _q_f32(q) -> list[float]:
    return [_f32(v) for v in q]


def quantize_sample(s: TelemetrySample) -> TelemetrySample:
    """The sample exactly as it comes back from ``write_tlog`` -> ``read_tlog``."""
    return TelemetrySample(
        t_s=round(s.t_s * 1e6) / 1e6,
        lat_deg=int(round(s.lat_deg * 1e7)) / 1e7, lon_deg=int(round(s.lon_deg * 1e7)) / 1e7,
        rel_alt_m=int(round(s.rel_alt_m * 1000)) / 1000.0,
        roll_rad=_f32(s.roll_rad), pitch_rad=_f32(s.pitch_rad), yaw_rad=_f32(s.yaw_rad),
        gimbal_q_wxyz=None if s.gimbal_q_wxyz is None else tuple(_q_f32(s.gimbal_q_wxyz)),
        gimbal_yaw_in_earth_frame=bool(s.gimbal_yaw_in_earth_frame),
        terrain_alt_m=None if s.terrain_alt_m is None else _f32(s.terrain_alt_m))


def _velocities_ned_cm_s(samples: Sequence[TelemetrySample]) -> np.ndarray:
    """Finite-difference ground velocity (n, 3) in NED cm/s, as an autopilot would send it."""
    n = len(samples)
    if n < 2:
        return np.zeros((n, 3))
    ref = samples[0]
    enu = camera.geodetic_to_enu([s.lat_deg for s in samples], [s.lon_deg for s in samples], 0.0,
                              ref.lat_deg, ref.lon_deg)
    enu[:, 2] = [s.rel_alt_m for s in samples]
    t = np.array([s.t_s for s in samples])
    v_enu = np.gradient(enu, t, axis=0) if np.all(np.diff(t) > 0) else np.zeros_like(enu)
    return np.stack([v_enu[:, 1], v_enu[:, 0], -v_enu[:, 2]], axis=1) * 100.0


def encode_tlog(samples: Sequence[TelemetrySample], *, system_id: int = 1, component_id: int = 1,
                gimbal_component_id: int = 154, t0_unix_s: float = DEFAULT_T0_UNIX_S,
                boot_offset_ms: int = 0, home_amsl_m: float = 0.0) -> bytes:
    """The bytes of a ``.tlog`` for ``samples`` (see the module docstring)."""
    samples = list(samples)
    if not samples:
        raise ValueError("write_tlog needs at least one sample")
    ts = [s.t_s for s in samples]
    if ts[0] < 0 or any(b < a for a, b in zip(ts, ts[1:])):
        raise ValueError("samples must be sorted by t_s and start at t_s >= 0")
    fc = mv.new_encoder(system_id, component_id)
    gim = mv.new_encoder(system_id, gimbal_component_id)
    t0_us = int(round(t0_unix_s * 1e6))
    has_gimbal = any(s.gimbal_q_wxyz is not None for s in samples)
    vel = _velocities_ned_cm_s(samples)
    out = bytearray()

    def rec(dt_us: int, enc, msg):
        out.extend(mv.tlog_record(t0_us + dt_us, msg.pack(enc)))
        enc.seq = (enc.seq + 1) % 256  # pymavlink numbers packets in send(), which we do not use

    def heartbeats(upto_us: int, state: list[int]):
        while state[0] <= upto_us:
            rec(state[0], fc, fc.heartbeat_encode(MAV_TYPE_QUADROTOR, MAV_AUTOPILOT_GENERIC, 0, 0, MAV_STATE_ACTIVE))
            if has_gimbal:
                rec(state[0], gim, gim.heartbeat_encode(MAV_TYPE_GIMBAL, MAV_AUTOPILOT_INVALID, 0, 0,
                                                        MAV_STATE_ACTIVE))
            state[0] += 1_000_000

    hb = [0]
    for s, v in zip(samples, vel):
        dt_us = int(round(s.t_s * 1e6))
        heartbeats(dt_us, hb)
        boot_ms = int(round(s.t_s * 1000)) + int(boot_offset_ms)
        rec(dt_us, fc, fc.system_time_encode(t0_us + dt_us, boot_ms))
        lat, lon = int(round(s.lat_deg * 1e7)), int(round(s.lon_deg * 1e7))
        rel_mm = int(round(s.rel_alt_m * 1000))
        hdg = int(round(math.degrees(s.yaw_rad) * 100)) % 36000
        rec(dt_us, fc, fc.global_position_int_encode(boot_ms, lat, lon, rel_mm + int(round(home_amsl_m * 1000)),
                                                     rel_mm, *(int(np.clip(round(c), -32767, 32767)) for c in v), hdg))
        rec(dt_us, fc, fc.attitude_encode(boot_ms, s.roll_rad, s.pitch_rad, s.yaw_rad, 0.0, 0.0, 0.0))
        if s.gimbal_q_wxyz is not None:
            flags = (mv.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME | mv.GIMBAL_DEVICE_FLAGS_YAW_LOCK
                     if s.gimbal_yaw_in_earth_frame else mv.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME)
            nan = float("nan")
            rec(dt_us, gim, gim.gimbal_device_attitude_status_encode(0, 0, boot_ms, flags, _q_f32(s.gimbal_q_wxyz),
                                                                     nan, nan, nan, 0, nan, nan, 0))
        if s.terrain_alt_m is not None:
            rel = s.rel_alt_m
            rec(dt_us, fc, fc.altitude_encode(boot_ms * 1000, home_amsl_m + rel, home_amsl_m + rel, rel, rel,
                                              s.terrain_alt_m, s.terrain_alt_m))
    return bytes(out)


def write_tlog(path: str | Path, samples: Sequence[TelemetrySample], *, system_id: int = 1, component_id: int = 1,
               gimbal_component_id: int = 154, t0_unix_s: float = DEFAULT_T0_UNIX_S, boot_offset_ms: int = 0,
               home_amsl_m: float = 0.0) -> Path:
    """Write ``samples`` as a ``.tlog`` of real MAVLink 2 packets (atomic). Returns the path."""
    data = encode_tlog(samples, system_id=system_id, component_id=component_id,
                       gimbal_component_id=gimbal_component_id, t0_unix_s=t0_unix_s,
                       boot_offset_ms=boot_offset_ms, home_amsl_m=home_amsl_m)
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path


# ----------------------------------------------------------------------------- reading

def records_to_log(records, *, path: Path | None, bad_packets: int = 0, height_source: str = "auto") -> TelemetryLog:
    """Build a ``TelemetryLog`` from decoded tlog records (``mavlink.Record``), times
    relative to the first record. Raises ``RangebenchError`` when there is no position.
    A record whose time goes back is dropped, not sorted into another's place, and a
    second log appended to the first (time restarting) is not read: both are listed in
    ``discontinuities`` (``log.monotone_times``). ``height_source``: see
    ``streams.height_rule``."""
    name = str(path) if path is not None else "telemetry"
    if not records:
        raise file_error(name, "no MAVLink messages")
    t0 = records[0].t_us
    keep, events = monotone_times([(r.t_us - t0) / 1e6 for r in records], restart_within_s=GAP_S)
    for e in events:
        e["record"] = e.pop("index") + 1
    streams = StreamSet(height_source)
    times_by_type: dict[str, list[float]] = defaultdict(list)
    for r, k in zip(records, keep):
        t = (r.t_us - t0) / 1e6
        if r.msg.get_type() == "BAD_DATA":
            bad_packets += 1
            continue
        if not k:
            continue
        streams.add(t, r.msg)
        times_by_type[r.msg.get_type()].append(t)
    _require_position(name, streams)
    _warn(name, streams, events)
    samples = streams.samples()
    if height_source == "rangefinder" and not len(streams.rangefinder):
        raise file_error(name, f"height_source rangefinder: no downward DISTANCE_SENSOR reading in range "
                               f"({streams.ranges['no_return']} no-return, {streams.ranges['not_down']} not "
                               f"pointing down)")
    disc = sorted(events + jumps(samples), key=lambda e: e["t_s"])
    return TelemetryLog(samples, path=path, messages=dict(streams.counts), rate_hz=rates(times_by_type),
                        bad_packets=bad_packets, t0_unix_us=t0, source="tlog", bad_values=streams.bad.to_dict(),
                        height=_height_record(streams, samples), discontinuities=disc)


def _require_position(name: str, streams: StreamSet) -> None:
    counts = streams.counts
    if not counts.get("GLOBAL_POSITION_INT"):
        seen = ", ".join(f"{k} x{v}" for k, v in counts.most_common(6))
        raise file_error(name, f"no position messages (GLOBAL_POSITION_INT) among {sum(counts.values())} "
                               f"MAVLink messages ({seen})")
    if not len(streams.pos):
        if streams.bad.count:
            raise file_error(name, f"no usable position: {streams.bad.count} message(s) had impossible values and "
                                   f"were skipped (first: {streams.bad.describe_first()}); the rest have no GPS fix")
        raise file_error(name, "no position messages with a GPS fix (all GLOBAL_POSITION_INT have lat = lon = 0)")


def _warn(name: str, streams: StreamSet, events: list[dict]) -> None:
    if streams.bad.count:
        log.warning("%s: skipped %d message(s) with impossible values (first: %s)", name, streams.bad.count,
                    streams.bad.describe_first())
    if not len(streams.att) and not len(streams.gim):
        log.warning("%s: no ATTITUDE and no gimbal attitude: assuming a level vehicle", name)
    for e in events[:BAD_EXAMPLES]:
        log.warning("%s: %s", name, describe_discontinuity(e))
    if len(events) > BAD_EXAMPLES:
        log.warning("%s: %d more records out of time order not used", name, len(events) - BAD_EXAMPLES)


def _height_record(streams: StreamSet, samples: list[TelemetrySample]) -> dict:
    """Where the heights of a log come from (``TelemetryLog.height``)."""
    n_terrain = sum(s.terrain_alt_m is not None for s in samples)
    out = {"kind": "relative", **streams.summary(), "samples_above_terrain": n_terrain,
           "note": f"height from {height_rule(streams.height_source)}"}
    if streams.height_source == "auto" and len(streams.rangefinder) and not len(streams.terrain):
        out["note"] += f" ({n_terrain} of {len(samples)} samples from the rangefinder)"
    if streams.ranges["no_return"]:
        out["note"] += f"; {streams.ranges['no_return']} rangefinder no-return reading(s) not used"
    return out


def read_tlog(path: str | Path, *, height_source: str = "auto") -> TelemetryLog:
    """Read a ``.tlog``. ``RangebenchError`` (one line naming the file) when it is missing,
    empty, not MAVLink, truncated mid-record or has no position; garbage between packets
    is skipped and counted in ``bad_packets``."""
    path = Path(path)
    if not path.is_file():
        raise file_error(path, "no such telemetry file")
    buf = path.read_bytes()
    if not buf:
        raise file_error(path, "empty file")
    fr = mv.frame_tlog(buf)
    if not fr.records:
        raise file_error(path, "not a MAVLink telemetry log (.tlog): no record of an 8-byte timestamp and a "
                               "MAVLink packet with a valid checksum found")
    if fr.truncated_at is not None:
        raise file_error(path, f"truncated: the record at byte {fr.truncated_at} of {len(buf)} is cut short "
                               f"(the file ends mid-packet after {len(fr.records)} good records)")
    if fr.bad_packets:
        log.warning("%s: skipped %d damaged stretches (%d bytes)", path, fr.bad_packets, fr.bad_bytes)
    return records_to_log(fr.records, path=path, bad_packets=fr.bad_packets, height_source=height_source)
