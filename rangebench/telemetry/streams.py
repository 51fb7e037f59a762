"""Assemble ``TelemetrySample``s from MAVLink messages, for files and live links alike.

Messages are checked where they come in (``check_message``): one whose field no vehicle
could send (inf/NaN, a latitude of 214 deg, an attitude of 1e30 rad) is skipped and
counted in ``StreamSet.bad``, so one hostile packet cannot stop a reader or a replay.

Each message type is its own time series; a sample is made at every GLOBAL_POSITION_INT
time, with the vehicle attitude, gimbal quaternion and height above terrain read from
their series at that time (exact when a message has that very time, interpolated
between neighbours otherwise, held at the ends). ``read_tlog`` and the live receiver use
the same code, so a replay that received every message reproduces the offline poses.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter

from rangebench import camera
from rangebench.telemetry import mavlink as mv
from rangebench.telemetry.log import MAX_ABS_ALT_M, BadValues
from rangebench.types import TelemetrySample


def _euler_at(a, b, u):
    qa = camera.R_to_quat(camera.euler_to_R(*a))
    qb = camera.R_to_quat(camera.euler_to_R(*b))
    return camera.R_to_euler(camera.quat_to_R(camera.quat_slerp(qa, qb, u)))


def _quat_at(a, b, u):
    return tuple(float(x) for x in camera.quat_slerp(a, b, u))


def _lerp_at(a, b, u):
    return a + u * (b - a)


def _hold_at(a, b, u):
    return a if u < 0.5 else b


MAX_ABS_ANGLE_RAD = 2 * math.pi + 1e-3  # MAVLink angles are -pi..pi (some send yaw 0..2pi)
HEIGHT_SOURCES = ("auto", "baro", "gps", "rangefinder")
# A downward rangefinder is taken as the height (automatically) only where it agrees with
# the barometric height within this much: ground under a drone is not 600 m lower at once.
RANGEFINDER_AGREE_M = 5.0
RANGEFINDER_AGREE_FRACTION = 0.20


def check_height_source(source: str) -> str:
    """``source`` when it is one of ``HEIGHT_SOURCES``, else a ``FieldError`` naming them."""
    if source not in HEIGHT_SOURCES:
        from rangebench.errors import field_error

        raise field_error("height_source", f"expected one of {', '.join(HEIGHT_SOURCES)}, got {source!r}")
    return source


def rangefinder_agrees(range_m: float, baro_m: float) -> bool:
    """Whether a rangefinder reading agrees with the barometric height (see ``RANGEFINDER_AGREE_M``)."""
    return abs(range_m - baro_m) <= max(RANGEFINDER_AGREE_M, RANGEFINDER_AGREE_FRACTION * abs(baro_m))


def height_rule(source: str) -> str:
    """What ``source`` means, in words (for outputs that use it)."""
    return {"auto": f"ALTITUDE.altitude_terrain when sent, else a downward rangefinder (DISTANCE_SENSOR, "
                    f"orientation 25, in range) where it agrees with the barometric height within "
                    f"{RANGEFINDER_AGREE_M:g} m or {RANGEFINDER_AGREE_FRACTION:.0%}, else the barometric height "
                    f"(GLOBAL_POSITION_INT.relative_alt)",
            "baro": "the barometric height (GLOBAL_POSITION_INT.relative_alt), as asked",
            "gps": "GPS altitude (GLOBAL_POSITION_INT.alt) minus the first fix's, as asked",
            "rangefinder": "the downward rangefinder (DISTANCE_SENSOR, orientation 25, in range), as asked"}[source]


def _finite_in(v, lo: float, hi: float) -> bool:
    try:
        return math.isfinite(v) and lo <= v <= hi
    except (TypeError, OverflowError):
        return False


def check_message(m) -> tuple[str, object] | None:
    """The first field of a MAVLink message that no vehicle could have sent (non-finite
    or out of range) as ``(field, value)``, or None when the message is usable.
    "Unknown" markers of the spec (lat = lon = 0, NaN / -1000 terrain, an all-zero
    gimbal quaternion) are not bad values: the message just carries no data."""
    typ = m.get_type()
    if typ == "GLOBAL_POSITION_INT":
        if not _finite_in(m.lat / 1e7, -90.0, 90.0):
            return ("lat", m.lat / 1e7)
        if not _finite_in(m.lon / 1e7, -180.0, 180.0):
            return ("lon", m.lon / 1e7)
        if not _finite_in(m.relative_alt / 1000.0, -MAX_ABS_ALT_M, MAX_ABS_ALT_M):
            return ("relative_alt", m.relative_alt / 1000.0)
    elif typ == "ATTITUDE":
        for name in ("roll", "pitch", "yaw"):
            if not _finite_in(getattr(m, name), -MAX_ABS_ANGLE_RAD, MAX_ABS_ANGLE_RAD):
                return (name, getattr(m, name))
    elif typ == "GIMBAL_DEVICE_ATTITUDE_STATUS":
        q = list(m.q)
        if any(v != 0 for v in q):
            if not all(_finite_in(v, -2.0, 2.0) for v in q):
                return ("q", q)
            if not 0.5 <= math.sqrt(sum(v * v for v in q)) <= 2.0:
                return ("q", q)  # a rotation quaternion has norm 1
    elif typ == "ALTITUDE":
        a = m.altitude_terrain
        if not math.isnan(a) and a > -1000 and not _finite_in(a, -MAX_ABS_ALT_M, MAX_ABS_ALT_M):
            return ("altitude_terrain", a)
    return None


class Series:
    """A time series that accepts values in any order (live links reorder) and is read
    at any time: exact at its own times, ``how`` in between, held outside."""

    def __init__(self, how=_lerp_at):
        self.t: list[float] = []
        self.v: list = []
        self.how = how

    def __len__(self):
        return len(self.t)

    def add(self, t: float, v) -> None:
        k = bisect.bisect_right(self.t, t)
        if k and self.t[k - 1] == t:
            self.v[k - 1] = v  # same time again (a duplicate): keep one
            return
        self.t.insert(k, t)
        self.v.insert(k, v)

    @property
    def last_t(self) -> float:
        return self.t[-1] if self.t else -math.inf

    def at(self, t: float):
        k = bisect.bisect_right(self.t, t) - 1
        if k < 0:
            return self.v[0]
        if self.t[k] == t or k == len(self.t) - 1:
            return self.v[k]
        u = (t - self.t[k]) / (self.t[k + 1] - self.t[k])
        return self.how(self.v[k], self.v[k + 1], u)


class StreamSet:
    """The vehicle's state series built from MAVLink messages of one system (the first
    that sends a GLOBAL_POSITION_INT with a fix)."""

    def __init__(self, height_source: str = "auto"):
        self.height_source = check_height_source(height_source)
        self.sysid: int | None = None
        self.counts: Counter = Counter()
        self.pos = Series(_hold_at)  # values: (lat_deg, lon_deg, rel_alt_m)
        self.att = Series(_euler_at)  # (roll, pitch, yaw) rad
        self.gim = Series(_quat_at)  # q wxyz
        self.gim_earth = Series(_hold_at)  # bool
        self.terrain = Series(_lerp_at)  # m, from ALTITUDE
        self.rangefinder = Series(_lerp_at)  # m, from a downward DISTANCE_SENSOR reading in range
        self.gps_alt = Series(_hold_at)  # m above sea level, GLOBAL_POSITION_INT.alt
        self.ranges = Counter()  # downward DISTANCE_SENSOR readings: in_range, no_return; not_down
        self.no_return = BadValues()  # the first few no-return readings, named
        self.pending: list[tuple[float, object]] = []  # messages seen before the system was known
        self.newest_t = -math.inf  # newest message time of any type
        self.bad = BadValues()  # messages skipped for an impossible field value

    def add(self, t_s: float, msg) -> None:
        """File one message at time ``t_s``; one with an impossible field value is
        counted in ``bad`` and skipped."""
        typ = msg.get_type()
        if typ == "BAD_DATA":
            return
        self.counts[typ] += 1
        if not _finite_in(t_s, -1e12, 1e12):
            self.bad.note(typ, "time", t_s, 0.0)
            return
        bad = check_message(msg)
        if bad is not None:
            self.bad.note(typ, bad[0], bad[1], t_s)
            return
        self.newest_t = max(self.newest_t, t_s)
        if self.sysid is None:
            if typ == "GLOBAL_POSITION_INT" and not (msg.lat == 0 and msg.lon == 0):
                self.sysid = msg.get_srcSystem()
                pend, self.pending = self.pending, []
                for t, m in pend:
                    self._file(t, m)
            else:
                if typ in ("ATTITUDE", "GIMBAL_DEVICE_ATTITUDE_STATUS", "ALTITUDE", "DISTANCE_SENSOR",
                           "GLOBAL_POSITION_INT"):
                    self.pending.append((t_s, msg))
                return
        self._file(t_s, msg)

    def _file(self, t: float, m) -> None:
        if m.get_srcSystem() != self.sysid:
            return
        typ = m.get_type()
        if typ == "GLOBAL_POSITION_INT":
            if not (m.lat == 0 and m.lon == 0):  # no GPS fix yet
                self.pos.add(t, (m.lat / 1e7, m.lon / 1e7, m.relative_alt / 1000.0))
                self.gps_alt.add(t, m.alt / 1000.0)
        elif typ == "ATTITUDE":
            self.att.add(t, (m.roll, m.pitch, m.yaw))
        elif typ == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            if any(v != 0 for v in m.q):
                self.gim.add(t, tuple(float(v) for v in m.q))
                self.gim_earth.add(t, mv.gimbal_yaw_in_earth_frame(m.flags))
        elif typ == "ALTITUDE":
            if not math.isnan(m.altitude_terrain) and m.altitude_terrain > -1000:
                self.terrain.add(t, float(m.altitude_terrain))
        elif typ == "DISTANCE_SENSOR":
            self._file_range(t, m)

    def _file_range(self, t: float, m) -> None:
        """A downward reading inside (min_distance, max_distance) is a range; at or beyond
        its maximum (the usual 'nothing seen', e.g. 655.35 m) or below its minimum it is
        a no-return, counted and never a height."""
        if m.orientation != mv.MAV_SENSOR_ROTATION_PITCH_270:
            self.ranges["not_down"] += 1
            return
        if m.current_distance >= m.max_distance or m.current_distance < m.min_distance:
            self.ranges["no_return"] += 1
            self.no_return.note("DISTANCE_SENSOR", "current_distance", m.current_distance / 100.0, t)
            return
        self.ranges["in_range"] += 1
        self.rangefinder.add(t, m.current_distance / 100.0)

    def caught_up(self, t: float) -> bool:
        """Whether every secondary series that exists has a value at or after ``t`` (so a
        sample at ``t`` will not change when more messages arrive in order)."""
        return all(s.last_t >= t for s in (self.att, self.gim, self.terrain, self.rangefinder) if len(s))

    def _height(self, t: float, rel: float) -> tuple[float, float | None]:
        """(relative height, height above terrain or None) at ``t`` by ``height_source``."""
        src = self.height_source
        if src == "baro":
            return rel, None
        if src == "gps":
            return float(self.gps_alt.at(t)) - float(self.gps_alt.v[0]), None
        rng = float(self.rangefinder.at(t)) if len(self.rangefinder) else None
        if src == "rangefinder":
            return rel, rng
        if len(self.terrain):
            return rel, float(self.terrain.at(t))
        return rel, rng if rng is not None and rangefinder_agrees(rng, rel) else None

    def summary(self) -> dict:
        """How heights were taken: the rule and the downward rangefinder's readings."""
        return {"height_source": self.height_source, "rule": height_rule(self.height_source),
                "rangefinder": {k: int(self.ranges[k]) for k in ("in_range", "no_return", "not_down")},
                "no_return_first": self.no_return.first}

    def sample(self, k: int) -> TelemetrySample:
        """The sample at the ``k``-th position time."""
        t = self.pos.t[k]
        lat, lon, rel = self.pos.v[k]
        roll, pitch, yaw = self.att.at(t) if len(self.att) else (0.0, 0.0, 0.0)
        rel, terrain = self._height(t, rel)
        return TelemetrySample(
            t_s=t, lat_deg=lat, lon_deg=lon, rel_alt_m=rel, roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw,
            gimbal_q_wxyz=self.gim.at(t) if len(self.gim) else None,
            gimbal_yaw_in_earth_frame=bool(self.gim_earth.at(t)) if len(self.gim_earth) else True,
            terrain_alt_m=terrain)

    def samples(self) -> list[TelemetrySample]:
        return [self.sample(k) for k in range(len(self.pos))]
