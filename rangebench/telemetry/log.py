"""A telemetry log as time series of ``TelemetrySample`` and its synchronisation onto
video frame times.

Time base: ``t_s`` of a sample is seconds since the log's origin. For a ``.tlog`` the
origin is the first record's timestamp (``read_tlog``) and sample times are the tlog
record timestamps of the GLOBAL_POSITION_INT messages, exact to the microsecond; for a
DJI ``.SRT`` it is the subtitle start time. Video frame ``i`` of a clip at ``fps`` is at
``i / fps + time_offset_s`` on that time base.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from rangebench import camera
from rangebench.errors import field_error, file_error
from rangebench.types import CameraPose, TelemetrySample

log = logging.getLogger(__name__)

GAP_S = 1.0  # an interval longer than this with no position is a gap
SNAP_S = 0.5e-6  # half the tlog's time resolution
MAX_ABS_ALT_M = 50_000.0  # no drone flies 50 km above (or below) its home: a broken value
BAD_EXAMPLES = 5  # how many bad values are named in a report
JUMP_MIN_M = 20.0  # a change of height or position smaller than this is never called a jump
JUMP_SPEED_M_S = 200.0  # ... nor one slower than this (20 m in 0.1 s): no drone climbs or flies so fast


@dataclass
class BadValues:
    """Messages skipped because a field held a non-finite or impossible value: a
    count, and the first few named (message, field, value, time)."""

    count: int = 0
    first: list[dict] = field(default_factory=list)

    def note(self, message: str, field_name: str, value, t_s: float) -> None:
        self.count += 1
        if len(self.first) < BAD_EXAMPLES:
            self.first.append({"message": message, "field": field_name, "value": _json_value(value),
                               "t_s": float(t_s)})

    def to_dict(self) -> dict:
        return {"count": self.count, "first": list(self.first)}

    def describe_first(self) -> str:
        """``ATTITUDE.yaw = inf at t=1.200 s`` for the first bad value ('' when none)."""
        if not self.first:
            return ""
        b = self.first[0]
        return f"{b['message']}.{b['field']} = {b['value']} at t={b['t_s']:.3f} s"


def _json_value(v):
    """A value as JSON can hold it: numbers stay numbers, inf/NaN become strings."""
    if isinstance(v, (list, tuple)):
        return [_json_value(x) for x in v]
    try:
        f = float(v)
    except (TypeError, ValueError, OverflowError):
        return str(v)
    return f if math.isfinite(f) else str(f)


def _attitude_quat(s: TelemetrySample) -> np.ndarray:
    return camera.R_to_quat(camera.euler_to_R(s.roll_rad, s.pitch_rad, s.yaw_rad))


def interpolate(a: TelemetrySample, b: TelemetrySample, t_s: float) -> TelemetrySample:
    """State at ``t_s`` between samples ``a`` (earlier) and ``b``: linear position and
    altitude, slerp of the vehicle attitude and the gimbal quaternion. Exactly ``a`` or
    ``b`` (with ``t_s``) at their own times."""
    span = b.t_s - a.t_s
    u = 0.0 if span <= 0 else (t_s - a.t_s) / span
    if u <= 0.0:
        return replace(a, t_s=float(t_s))
    if u >= 1.0:
        return replace(b, t_s=float(t_s))
    lerp = lambda x, y: x + u * (y - x)  # noqa: E731
    roll, pitch, yaw = camera.R_to_euler(camera.quat_to_R(camera.quat_slerp(_attitude_quat(a), _attitude_quat(b), u)))
    gq = None
    if a.gimbal_q_wxyz is not None and b.gimbal_q_wxyz is not None:
        gq = tuple(float(v) for v in camera.quat_slerp(a.gimbal_q_wxyz, b.gimbal_q_wxyz, u))
    elif a.gimbal_q_wxyz is not None or b.gimbal_q_wxyz is not None:
        gq = (a if u < 0.5 else b).gimbal_q_wxyz
    terrain = None
    if a.terrain_alt_m is not None and b.terrain_alt_m is not None:
        terrain = lerp(a.terrain_alt_m, b.terrain_alt_m)
    elif a.terrain_alt_m is not None or b.terrain_alt_m is not None:
        terrain = (a if u < 0.5 else b).terrain_alt_m
    return TelemetrySample(
        t_s=float(t_s), lat_deg=lerp(a.lat_deg, b.lat_deg), lon_deg=lerp(a.lon_deg, b.lon_deg),
        rel_alt_m=lerp(a.rel_alt_m, b.rel_alt_m), roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw,
        gimbal_q_wxyz=gq, gimbal_yaw_in_earth_frame=(a if u < 0.5 else b).gimbal_yaw_in_earth_frame,
        terrain_alt_m=terrain)


@dataclass
class TelemetryLog:
    """Telemetry read from a file (or received live).

    ``samples``: one per position message, sorted by ``t_s``. ``messages``: count per
    MAVLink message type (for SRT: ``{"SRT": n}``). ``rate_hz``: per type. ``gaps``:
    ``[start_s, end_s]`` intervals longer than 1 s with no position. ``bad_packets``:
    damaged stretches skipped. ``bad_values``: messages (SRT: subtitles) skipped for an
    impossible field value, ``{"count": n, "first": [{message, field, value, t_s}, ...]}``.
    ``t0_unix_us``: wall-clock time of ``t_s = 0`` when known.
    """

    samples: list[TelemetrySample]
    path: Path | None = None
    messages: dict[str, int] = field(default_factory=dict)
    rate_hz: dict[str, float] = field(default_factory=dict)
    bad_packets: int = 0
    t0_unix_us: int | None = None
    source: str = "tlog"
    frame_numbers: list[int] | None = None  # SRT frame counters, one per sample
    focal_len_mm: list[float] | None = None  # SRT focal lengths, one per sample (None where absent)
    bad_values: dict = field(default_factory=lambda: {"count": 0, "first": []})
    height: dict | None = None  # where the heights come from: {"kind", "fields", "note", ...}
    discontinuities: list[dict] = field(default_factory=list)  # time going back, jumps (see ``jumps``)
    srt: dict | None = None  # SRT only: time base, GPS order, skipped subtitles by kind
    user_given: dict = field(default_factory=dict)  # values the user gave instead of the file's (altitude_m, ...)

    def __post_init__(self):
        self.samples = sorted(self.samples, key=lambda s: s.t_s)
        self._t = np.array([s.t_s for s in self.samples], float)

    @property
    def name(self) -> str:
        return str(self.path) if self.path is not None else "telemetry"

    @property
    def start_s(self) -> float:
        return float(self._t[0]) if len(self._t) else 0.0

    @property
    def end_s(self) -> float:
        return float(self._t[-1]) if len(self._t) else 0.0

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def gaps(self) -> list[list[float]]:
        if len(self._t) < 2:
            return []
        d = np.diff(self._t)
        return [[float(self._t[k]), float(self._t[k + 1])] for k in np.flatnonzero(d > GAP_S)]

    @property
    def rel_alt_range_m(self) -> list[float]:
        alts = [s.rel_alt_m for s in self.samples]
        return [float(min(alts)), float(max(alts))] if alts else [float("nan"), float("nan")]

    def covers(self, t0_s: float, t1_s: float, tol_s: float = SNAP_S) -> bool:
        return bool(len(self._t)) and t0_s >= self._t[0] - tol_s and t1_s <= self._t[-1] + tol_s

    def require_cover(self, t0_s: float, t1_s: float) -> None:
        """RangebenchError naming the file when the log does not cover ``[t0_s, t1_s]``."""
        if not self.covers(t0_s, t1_s):
            raise file_error(self.name, f"telemetry covers {self.start_s:.2f}-{self.end_s:.2f} s, "
                                        f"the clip needs {t0_s:.2f}-{t1_s:.2f} s")

    def sample_at(self, t_s: float) -> TelemetrySample:
        """The interpolated state at ``t_s`` (see ``interpolate``)."""
        return self.samples_at([t_s])[0]

    def samples_at(self, times_s: Sequence[float]) -> list[TelemetrySample]:
        """Interpolated states at each of ``times_s`` (n,); one error for the whole range
        when any time is outside the log."""
        times = np.asarray(times_s, float).reshape(-1)
        if not len(times):
            return []
        self.require_cover(float(times.min()), float(times.max()))
        in_gap = [g for g in self.gaps if np.any((times > g[0]) & (times < g[1]))]
        if in_gap:
            log.warning("%s: %d frame time(s) fall in telemetry gaps > %.0f s (%s); interpolating across them",
                        self.name, int(sum(np.sum((times > a) & (times < b)) for a, b in in_gap)), GAP_S,
                        ", ".join(f"{a:.2f}-{b:.2f} s" for a, b in in_gap))
        out = []
        for t in times:
            k = int(np.searchsorted(self._t, t + SNAP_S, side="right")) - 1
            k = min(max(k, 0), len(self.samples) - 1)
            # A frame time within half a microsecond of a sample (the tlog's resolution)
            # takes that sample as is, so that frames at i / fps hit samples written there.
            if abs(self._t[k] - t) <= SNAP_S or k == len(self.samples) - 1:
                out.append(replace(self.samples[k], t_s=float(t)))
            else:
                out.append(interpolate(self.samples[k], self.samples[k + 1], float(t)))
        return out

    def summary(self) -> dict:
        """What ``rangebench telemetry info`` reports."""
        extra = {}
        if self.frame_numbers:
            extra["frame_numbers"] = [int(self.frame_numbers[0]), int(self.frame_numbers[-1])]
        if self.focal_len_mm and any(f is not None for f in self.focal_len_mm):
            extra["focal_len_mm"] = sorted({float(f) for f in self.focal_len_mm if f is not None})
        if self.srt is not None:
            extra["srt"] = self.srt
        return {**self._summary(), **extra}

    def _summary(self) -> dict:
        return {"file": self.name, "source": self.source, "duration_s": self.duration_s,
                "start_s": self.start_s, "end_s": self.end_s, "n_samples": len(self.samples),
                "messages": dict(sorted(self.messages.items())), "rel_alt_m": self.rel_alt_range_m,
                "rate_hz": dict(sorted(self.rate_hz.items())), "gaps": self.gaps,
                "bad_packets": self.bad_packets, "bad_values": self.bad_values,
                "has_gimbal": any(s.gimbal_q_wxyz is not None for s in self.samples),
                "has_terrain_alt": any(s.terrain_alt_m is not None for s in self.samples),
                "height": self.height, "discontinuities": self.discontinuities, "user_given": self.user_given}


def check_user_values(where, *, altitude_m: float | None = None, pitch_deg: float | None = None,
                      ground_alt_m: float | None = None) -> None:
    """``FieldError`` naming the field when a user-given value is no height / pitch."""
    if altitude_m is not None and not (math.isfinite(altitude_m) and 0 < altitude_m <= MAX_ABS_ALT_M):
        raise field_error("altitude_m", f"expected the height flown above the ground in (0, {MAX_ABS_ALT_M:.0f}] m, "
                                        f"got {altitude_m}")
    if pitch_deg is not None and not (math.isfinite(pitch_deg) and -90 <= pitch_deg <= 90):
        raise field_error("pitch_deg", f"expected a camera pitch in [-90, 90] degrees (-90 = straight down), "
                                       f"got {pitch_deg}")
    if ground_alt_m is not None and not (math.isfinite(ground_alt_m) and abs(ground_alt_m) <= MAX_ABS_ALT_M):
        raise field_error("ground_alt_m", f"expected the take-off point's altitude above sea level in metres, "
                                          f"got {ground_alt_m}")


def with_user_values(log: TelemetryLog, *, altitude_m: float | None = None,
                     pitch_deg: float | None = None) -> TelemetryLog:
    """``log`` with the height flown (``altitude_m``) and/or the camera pitch
    (``pitch_deg``) the user gives in place of the file's, for every sample; the log's
    ``user_given`` and ``height`` say so. The gimbal keeps its yaw (and roll) where the
    file has one; without, the camera looks along the aircraft's heading."""
    if altitude_m is None and pitch_deg is None:
        return log
    samples = [user_sample(s, altitude_m=altitude_m, pitch_deg=pitch_deg) for s in log.samples]
    given, height = dict(log.user_given), log.height
    if altitude_m is not None:
        given["altitude_m"] = float(altitude_m)
        height = {"kind": "user-given", "altitude_m": float(altitude_m), "fields": [],
                  "note": f"height {altitude_m:g} m user-given (altitude_m); the file's heights are not used"}
    if pitch_deg is not None:
        given["pitch_deg"] = float(pitch_deg)
    return replace(log, samples=samples, user_given=given, height=height)


def user_sample(s: TelemetrySample, *, altitude_m: float | None = None,
                pitch_deg: float | None = None) -> TelemetrySample:
    """One sample with the user-given height and/or camera pitch (see ``with_user_values``)."""
    if altitude_m is not None:
        s = replace(s, rel_alt_m=float(altitude_m), terrain_alt_m=None)
    if pitch_deg is not None:
        s = _with_pitch(s, math.radians(pitch_deg))
    return s


def _with_pitch(s: TelemetrySample, pitch_rad: float) -> TelemetrySample:
    roll, yaw, earth = 0.0, 0.0, False
    if s.gimbal_q_wxyz is not None:
        roll, _, yaw = camera.R_to_euler(camera.quat_to_R(s.gimbal_q_wxyz))
        earth = s.gimbal_yaw_in_earth_frame
    q = camera.R_to_quat(camera.euler_to_R(roll, pitch_rad, yaw))
    return replace(s, gimbal_q_wxyz=tuple(float(v) for v in q), gimbal_yaw_in_earth_frame=earth)


def frame_times(n_frames: int, fps: float, time_offset_s: float = 0.0) -> np.ndarray:
    """Telemetry time of each video frame: ``i / fps + time_offset_s`` (n_frames,)."""
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    return np.arange(int(n_frames)) / float(fps) + float(time_offset_s)


def poses_for_frames(log: TelemetryLog, n_frames: int, fps: float, ref: camera.GeoReference, *,
                     time_offset_s: float = 0.0, mount_pitch_rad: float = -np.pi / 2) -> list[CameraPose]:
    """Camera pose of every frame of a clip (``rangebench.camera.pose_from_telemetry`` of
    the telemetry interpolated at ``frame_times``). RangebenchError when the log does
    not cover the clip."""
    return [camera.pose_from_telemetry(s, ref, mount_pitch_rad)
            for s in log.samples_at(frame_times(n_frames, fps, time_offset_s))]


def monotone_times(times_s: Sequence[float], restart_within_s: float = GAP_S) -> tuple[list[bool], list[dict]]:
    """Which of the records at ``times_s`` (file order) to keep so that time never goes
    back, and what was dropped, as discontinuity events ``{kind, t_s, to_t_s, index,
    dropped}``. Nothing is re-sorted into another record's place:

    - ``time_restart``: time goes back to within ``restart_within_s`` of the first
      record and the next record stays back (a second log appended): the rest is dropped;
    - ``time_jump``: one record far ahead of both neighbours (a damaged time): dropped;
    - ``time_back``: any other record earlier than the last kept one: dropped."""
    t = [float(v) for v in times_s]
    n = len(t)
    keep, events = [True] * n, []
    last, first = -math.inf, None
    for k in range(n):
        nxt = t[k + 1] if k + 1 < n else None
        if t[k] >= last:
            if _is_spike(t, k, last, restart_within_s):
                keep[k] = False
                events.append({"kind": "time_jump", "t_s": t[k + 1], "to_t_s": t[k], "index": k, "dropped": 1})
                continue
            last = t[k]
            first = t[k] if first is None else first
            continue
        if t[k] <= first + restart_within_s and (nxt is None or nxt < last):
            keep[k:] = [False] * (n - k)
            events.append({"kind": "time_restart", "t_s": last, "to_t_s": t[k], "index": k, "dropped": n - k})
            break
        keep[k] = False
        events.append({"kind": "time_back", "t_s": last, "to_t_s": t[k], "index": k, "dropped": 1})
    return keep, events


def _is_spike(t: list[float], k: int, last: float, far_s: float) -> bool:
    """Record ``k`` is far ahead (> ``far_s``) of the record after it, which follows on
    from the records before ``k``: a damaged time, not the others going back."""
    if k + 1 >= len(t):
        return False
    nxt = t[k + 1]
    return last <= nxt and t[k] - nxt > far_s and (k + 2 >= len(t) or t[k + 2] >= nxt)


def jumps(samples: Sequence[TelemetrySample], labels: Sequence | None = None, what: str = "sample") -> list[dict]:
    """Changes between consecutive samples (sorted by time) that no aircraft can make:
    height or horizontal position moving more than ``JUMP_MIN_M`` at over
    ``JUMP_SPEED_M_S``. ``{kind: height_jump | position_jump, t_s, from_t_s, from_m, to_m
    | distance_m, <what>: label}``."""
    out = []
    for k in range(1, len(samples)):
        a, b = samples[k - 1], samples[k]
        dt = max(b.t_s - a.t_s, 0.0)
        label = {what: labels[k]} if labels is not None else {}
        dh = b.rel_alt_m - a.rel_alt_m
        if abs(dh) > JUMP_MIN_M and abs(dh) > JUMP_SPEED_M_S * dt:
            out.append({"kind": "height_jump", "t_s": b.t_s, "from_t_s": a.t_s, "from_m": a.rel_alt_m,
                        "to_m": b.rel_alt_m, **label})
        d = _ground_distance_m(a, b)
        if d > JUMP_MIN_M and d > JUMP_SPEED_M_S * dt:
            out.append({"kind": "position_jump", "t_s": b.t_s, "from_t_s": a.t_s, "distance_m": d, **label})
    return out


def _ground_distance_m(a: TelemetrySample, b: TelemetrySample) -> float:
    """Horizontal distance (m) between two fixes (equirectangular: exact enough for jumps)."""
    r = 6_371_000.0
    dlat = math.radians(b.lat_deg - a.lat_deg)
    dlon = math.radians(b.lon_deg - a.lon_deg) * math.cos(math.radians((a.lat_deg + b.lat_deg) / 2))
    return r * math.hypot(dlat, dlon)


def describe_discontinuity(e: dict) -> str:
    """One phrase for a discontinuity event (``telemetry info``, warnings)."""
    k = e.get("kind")
    where = "".join(f" ({w} {e[w]})" for w in ("subtitle", "record") if w in e)
    if k == "height_jump":
        return (f"height jumps {e['from_m']:.2f} -> {e['to_m']:.2f} m in {e['t_s'] - e['from_t_s']:.3f} s "
                f"at {e['t_s']:.3f} s{where}")
    if k == "position_jump":
        return f"position jumps {e['distance_m']:.0f} m in {e['t_s'] - e['from_t_s']:.3f} s at {e['t_s']:.3f} s{where}"
    if k == "height_source_change":
        return f"height field changes {e['from']} -> {e['to']} at {e['t_s']:.3f} s{where} (two recordings in one file?)"
    if k == "time_restart":
        return (f"time restarts {e['t_s']:.3f} -> {e['to_t_s']:.3f} s{where}: a second log appended? its "
                f"{e['dropped']} record(s) not used")
    if k == "time_jump":
        return f"a record stamped {e['to_t_s']:.3f} s among records at {e['t_s']:.3f} s{where}: not used"
    if k == "time_back":
        return f"time goes back {e['t_s']:.3f} -> {e['to_t_s']:.3f} s{where}: that record not used"
    return str(e)


def rates(times_by_type: dict[str, list[float]]) -> dict[str, float]:
    """Mean message rate per type: (count - 1) / span."""
    out = {}
    for k, ts in times_by_type.items():
        if len(ts) > 1 and ts[-1] > ts[0]:
            out[k] = (len(ts) - 1) / (ts[-1] - ts[0])
    return out
