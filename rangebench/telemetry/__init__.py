"""Drone telemetry: MAVLink ``.tlog`` files and live streams, DJI ``.SRT`` subtitles,
and their synchronisation onto video frames. The only package that imports pymavlink
(``mavlink.py``, ``live.py``).

Time base (see ``log.py``): ``t_s`` is seconds since the log's first record (tlog) or
the subtitle start (SRT); frame ``i`` is at ``i / fps + time_offset_s``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

from rangebench.errors import field_error, file_error
from rangebench.telemetry.log import (
    GAP_S,
    TelemetryLog,
    check_user_values,
    frame_times,
    interpolate,
    poses_for_frames,
    with_user_values,
)
from rangebench.telemetry.srt import parse_srt, read_srt
from rangebench.telemetry.streams import check_height_source
from rangebench.telemetry.tlog import encode_tlog, quantize_sample, read_tlog, write_tlog

__all__ = ["GAP_S", "TelemetryLog", "check_user_values", "encode_tlog", "frame_times", "interpolate",
           "load_telemetry", "parse_srt", "poses_for_frames", "quantize_sample", "read_srt", "read_tlog",
           "with_user_values", "write_tlog"]


def load_telemetry(path: str | Path, *, time_offset_s: float = 0.0, altitude_m: float | None = None,
                   pitch_deg: float | None = None, ground_alt_m: float | None = None,
                   height_source: str = "auto") -> TelemetryLog:
    """Read a ``.tlog`` or DJI ``.SRT`` (by extension, else by content).

    ``time_offset_s`` shifts every sample time: ``t_s(new) = t_s(file) - time_offset_s``,
    i.e. it is the telemetry time of video frame 0. ``altitude_m`` / ``pitch_deg``: the
    height flown and the camera pitch as the user gives them, used for every sample
    instead of the file's (``with_user_values``); ``ground_alt_m``: the take-off point's
    altitude above sea level, for SRT files with absolute heights only;
    ``height_source``: auto | baro | gps | rangefinder for a tlog (``streams.height_rule``).
    """
    path = Path(path)
    if not path.is_file():
        raise file_error(path, "no such telemetry file")
    if not math.isfinite(time_offset_s) or abs(time_offset_s) > 1e9:
        raise file_error(path, f"time offset: expected a finite number of seconds, got {time_offset_s}")
    check_user_values(path, altitude_m=altitude_m, pitch_deg=pitch_deg, ground_alt_m=ground_alt_m)
    check_height_source(height_source)
    ext = path.suffix.lower()
    if ext != ".srt" and ext != ".tlog":
        ext = ".srt" if b"-->" in path.read_bytes()[:4096] else ".tlog"
    if ext == ".srt":
        if height_source not in ("auto", "baro"):
            raise field_error("height_source", f"{path}: a DJI subtitle file has no {height_source} height; "
                                               f"expected auto or baro")
        log = read_srt(path, altitude_m=altitude_m, ground_alt_m=ground_alt_m)
    else:
        log = read_tlog(path, height_source=height_source)
    if time_offset_s:
        log = replace(log, samples=[replace(s, t_s=s.t_s - time_offset_s) for s in log.samples])
    return with_user_values(log, altitude_m=altitude_m, pitch_deg=pitch_deg)
