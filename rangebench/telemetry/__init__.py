"""Drone telemetry: MAVLink ``.tlog`` files and live streams, DJI ``.SRT`` subtitles,
and their synchronisation onto video frames. The only package that imports pymavlink
(``mavlink.py``, ``live.py``).

Time base (see ``log.py``): ``t_s`` is seconds since the log's first record (tlog) or
the subtitle start (SRT); frame ``i`` is at ``i / fps + time_offset_s``.
"""

from __future__ import annotations

from pathlib import Path

from rangebench.errors import file_error
from rangebench.telemetry.log import GAP_S, TelemetryLog, frame_times, interpolate, poses_for_frames
from rangebench.telemetry.srt import parse_srt, read_srt
from rangebench.telemetry.tlog import encode_tlog, quantize_sample, read_tlog, write_tlog

__all__ = ["GAP_S", "TelemetryLog", "encode_tlog", "frame_times", "interpolate", "load_telemetry", "parse_srt",
           "poses_for_frames", "quantize_sample", "read_srt", "read_tlog", "write_tlog"]


def load_telemetry(path: str | Path, *, time_offset_s: float = 0.0) -> TelemetryLog:
    """Read a ``.tlog`` or DJI ``.SRT`` (by extension, else by content).

    ``time_offset_s`` shifts every sample time: ``t_s(new) = t_s(file) - time_offset_s``,
    i.e. it is the telemetry time of video frame 0.
    """
    import math
    from dataclasses import replace

    path = Path(path)
    if not path.is_file():
        raise file_error(path, "no such telemetry file")
    if not math.isfinite(time_offset_s) or abs(time_offset_s) > 1e9:
        raise file_error(path, f"time offset: expected a finite number of seconds, got {time_offset_s}")
    ext = path.suffix.lower()
    if ext == ".srt":
        log = read_srt(path)
    elif ext == ".tlog":
        log = read_tlog(path)
    else:
        head = path.read_bytes()[:4096]
        looks_srt = b"-->" in head
        log = read_srt(path) if looks_srt else read_tlog(path)
    if time_offset_s:
        log = TelemetryLog([replace(s, t_s=s.t_s - time_offset_s) for s in log.samples], path=log.path,
                           messages=log.messages, rate_hz=log.rate_hz, bad_packets=log.bad_packets,
                           t0_unix_us=log.t0_unix_us, source=log.source, frame_numbers=log.frame_numbers,
                           focal_len_mm=log.focal_len_mm, bad_values=log.bad_values)
    return log
