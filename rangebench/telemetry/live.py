"""Live MAVLink: a receiving link with link-state and drop accounting, a paced tlog
source (the same interface, for replay from a file) and a tlog sender with optional
fault injection (loss, duplicates, reordering, garbage, silence) for tests and demos.

Connection strings are pymavlink's: ``udpin:HOST:PORT`` (``udpin:PORT`` binds
127.0.0.1, never all interfaces unless the user writes ``udpin:0.0.0.0:PORT``),
``udpout:HOST:PORT``, ``tcp:HOST:PORT`` (connect), ``tcpin:HOST:PORT`` (listen), and
serial devices ``/dev/ttyUSB0`` or ``/dev/ttyUSB0,57600``.

Message time (live): ``time_boot_ms`` of the sender (``ALTITUDE.time_usec``), in
seconds; HEARTBEAT has none and is only counted. For a log written by ``write_tlog``
with ``boot_offset_ms=0`` this equals the log's ``t_s``.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rangebench.errors import RangebenchError, field_error, file_error
from rangebench.telemetry import mavlink as mv

log = logging.getLogger(__name__)

STALE_AFTER_S = 2.0
LOST_AFTER_S = 10.0
WAITING, RECEIVING, STALE, LOST = "waiting", "receiving", "stale", "lost"


def normalize_device(device: str) -> str:
    """Fill in the loopback host where a UDP/TCP listening string leaves it out."""
    d = device.strip()
    for prefix in ("udpin:", "udp:", "tcpin:"):
        if d.startswith(prefix):
            rest = d[len(prefix):]
            if rest.isdigit():
                return f"{prefix}127.0.0.1:{rest}"
            if rest.startswith(":") and rest[1:].isdigit():
                return f"{prefix}127.0.0.1{rest}"
    return d


def message_time_s(msg) -> float | None:
    """Sender time of a message in seconds (``time_boot_ms``; ALTITUDE ``time_usec``)."""
    if msg.get_type() == "ALTITUDE":
        return msg.time_usec / 1e6
    tb = getattr(msg, "time_boot_ms", None)
    return None if tb is None else tb / 1000.0


@dataclass
class LinkStats:
    """What a link received and dropped. ``lost``: packets missing by MAVLink sequence
    numbers (per system/component; a late packet that arrives after all is taken off
    again and counted in ``reordered``); ``duplicates``: repeated sequence numbers,
    dropped; ``crc_failures``: packets whose checksum failed; ``bad_data``/
    ``garbage_bytes``: other unparsable bytes skipped."""

    received: Counter = field(default_factory=Counter)
    packets: int = 0
    lost_by_component: Counter = field(default_factory=Counter)  # "sys/comp" -> lost (net of late arrivals)
    lost: int = 0
    duplicates: int = 0
    reordered: int = 0
    crc_failures: int = 0
    bad_data: int = 0
    garbage_bytes: int = 0

    def dropped(self) -> dict:
        return {"lost": self.lost, "duplicates": self.duplicates, "reordered": self.reordered,
                "crc_failures": self.crc_failures, "bad_data": self.bad_data, "garbage_bytes": self.garbage_bytes,
                "lost_by_component": dict(sorted(self.lost_by_component.items()))}


class SeqTracker:
    """MAVLink sequence numbers per (system, component): gaps, duplicates, late packets.

    The 8-bit sequence number wraps every 256 packets; where a message carries a sender
    time, a jump that looks backwards but is newer in time is a long gap, and gaps of
    more than 256 packets are estimated from the component's packet rate.
    """

    def __init__(self, stats: LinkStats, window: int = 32):
        self.stats = stats
        self.last: dict[tuple[int, int], tuple[int, float | None]] = {}
        self.recent: dict[tuple[int, int], list[int]] = {}
        self.span: dict[tuple[int, int], list[float]] = {}  # [first time, last time, seq advance]
        self.window = window

    def accept(self, msg, t_s: float | None = None) -> bool:
        """Account for ``msg`` (sender time ``t_s`` when it has one); False when it is a
        duplicate (to be dropped)."""
        key = (msg.get_srcSystem(), msg.get_srcComponent())
        seq = msg.get_seq()
        recent = self.recent.setdefault(key, [])
        if seq in recent:
            self.stats.duplicates += 1
            return False
        recent.append(seq)
        if len(recent) > self.window:
            recent.pop(0)
        if key not in self.last:
            self.last[key] = (seq, t_s)
            return True
        last_seq, last_t = self.last[key]
        d = (seq - last_seq) % 256
        newer = t_s is not None and last_t is not None and t_s > last_t
        older = t_s is not None and last_t is not None and t_s < last_t
        if (d < 128 and not older) or newer:
            gap = d - 1
            sp = self.span.get(key)
            if newer and sp is not None and sp[1] > sp[0]:
                expected = (t_s - last_t) * sp[2] / (sp[1] - sp[0]) - 1
                wraps = int(round((expected - gap) / 256))
                gap += 256 * max(0, wraps)
            self.stats.lost += gap
            self.stats.lost_by_component[f"{key[0]}/{key[1]}"] += gap
            if t_s is not None:
                if sp is None and last_t is not None:
                    sp = self.span[key] = [last_t, last_t, 0.0]
                if sp is not None:
                    sp[1], sp[2] = t_s, sp[2] + gap + 1
            self.last[key] = (seq, t_s if t_s is not None else last_t)
        else:  # older than the newest: it was counted lost, it came late
            self.stats.reordered += 1
            self.stats.lost = max(0, self.stats.lost - 1)
            c = f"{key[0]}/{key[1]}"
            self.stats.lost_by_component[c] = max(0, self.stats.lost_by_component[c] - 1)
        return True


class LinkState:
    """receiving / stale (no packet for ``stale_after_s``) / lost (``lost_after_s``);
    ``waiting`` before the first packet. Changes are kept with their wall time."""

    def __init__(self, t0_wall: float, stale_after_s: float = STALE_AFTER_S, lost_after_s: float = LOST_AFTER_S):
        self.t0 = t0_wall
        self.stale_after_s, self.lost_after_s = stale_after_s, lost_after_s
        self.state = WAITING
        self.last_rx: float | None = None
        self.changes: list[dict] = []

    def update(self, now: float, got_packet: bool, telemetry_t_s: float | None = None) -> str:
        if got_packet:
            self.last_rx = now
            new = RECEIVING
        elif self.last_rx is None:
            new = WAITING
        else:
            quiet = now - self.last_rx
            new = LOST if quiet >= self.lost_after_s else STALE if quiet >= self.stale_after_s else RECEIVING
        if new != self.state:
            self.changes.append({"wall_s": round(now - self.t0, 3), "from": self.state, "to": new,
                                 "telemetry_t_s": telemetry_t_s})
            log.info("link %s -> %s", self.state, new)
            self.state = new
        return new


class MavlinkSource:
    """A live MAVLink link through pymavlink (``mavutil.mavlink_connection``).

    ``poll(timeout_s)`` returns the messages that arrived (duplicates dropped, bad data
    counted); it never raises on damaged input.
    """

    def __init__(self, device: str, *, baud: int = 57600):
        from pymavlink import mavutil

        self.device = normalize_device(device)
        dev = self.device
        if "," in dev and dev.rsplit(",", 1)[1].isdigit() and ":" not in dev.split(",")[0][:6]:
            dev, b = dev.rsplit(",", 1)  # serial "DEVICE,BAUD"
            baud = int(b)
        try:
            # pymavlink prints connection retries on stdout, which `--json` keeps for the result
            with contextlib.redirect_stdout(sys.stderr):
                self.conn = mavutil.mavlink_connection(dev, baud=baud, dialect="all", robust_parsing=True,
                                                       source_system=255, autoreconnect=False)
        except OSError as e:
            raise RangebenchError(f"{self.device}: cannot open the MAVLink link ({e.strerror or e})") from None
        except Exception as e:  # pymavlink raises ValueError/SerialException for bad strings
            raise RangebenchError(f"{self.device}: cannot open the MAVLink link ({e})") from None
        self.stats = LinkStats()
        self.seq = SeqTracker(self.stats)
        self.ended = False  # a live link never ends by itself
        # Packets are found by our own scanner (robust to garbage: a failed packet is
        # re-scanned from the next byte); UDP datagrams carry whole packets, byte streams
        # (TCP, serial) keep a cut-off packet for the next read.
        self._datagrams = isinstance(self.conn, mavutil.mavudp)
        self._dec = mv.new_decoder()
        self._buf = bytearray()

    def poll(self, timeout_s: float = 0.05, max_reads: int = 1000) -> list:
        out = []
        try:
            if not self.conn.select(timeout_s):
                return out
            for _ in range(max_reads):
                data = self.conn.recv(65536)
                if not data:
                    break
                if self._datagrams:
                    scan, _ = mv.scan_packets(self._dec, data, final=True)
                else:
                    self._buf.extend(data.encode("latin-1") if isinstance(data, str) else data)
                    scan, used = mv.scan_packets(self._dec, self._buf, final=False)
                    del self._buf[:used]
                    if len(self._buf) > 4096:  # cannot be a packet start any more
                        self._buf.clear()
                self.stats.crc_failures += scan.crc_failures
                self.stats.bad_data += scan.bad_stretches
                self.stats.garbage_bytes += scan.bad_bytes
                for m in scan.messages:
                    self._account(m, out)
        except (OSError, ConnectionError) as e:
            log.warning("%s: read failed (%s); continuing", self.device, e)
        return out

    def _account(self, m, out: list) -> None:
        typ = m.get_type()
        if typ == "BAD_DATA":
            reason = str(getattr(m, "reason", ""))
            if "CRC" in reason:
                self.stats.crc_failures += 1
            else:
                self.stats.bad_data += 1
            self.stats.garbage_bytes += len(getattr(m, "data", b"") or b"")
            return
        self.stats.packets += 1
        if not self.seq.accept(m, message_time_s(m)):
            return
        self.stats.received[typ] += 1
        out.append(m)

    def close(self) -> None:
        try:
            self.conn.close()
        except Exception:  # closing a dead serial port or socket must not mask the result
            pass


class TlogSource:
    """A ``.tlog`` played back at its recorded timing (``speed`` x), same interface as
    ``MavlinkSource``; ``ended`` once every record has been delivered."""

    def __init__(self, path: str | Path, *, speed: float = 1.0):
        if not speed > 0:
            raise field_error("speed", f"expected > 0, got {speed}")
        path = Path(path)
        self.device = str(path)
        if not path.is_file():
            raise file_error(path, "no such telemetry file")
        fr = mv.frame_tlog(path.read_bytes())
        if not fr.records:
            raise file_error(path, "not a MAVLink telemetry log (.tlog): no valid record found")
        self.records = fr.records
        self.speed = float(speed)
        self.stats = LinkStats(bad_data=fr.bad_packets, garbage_bytes=fr.bad_bytes)
        self.seq = SeqTracker(self.stats)
        self.i = 0
        self.t_start: float | None = None
        self.ended = False

    def poll(self, timeout_s: float = 0.05, max_messages: int = 10_000) -> list:
        now = time.monotonic()
        if self.t_start is None:
            self.t_start = now
        t0 = self.records[0].t_us
        due = lambda r: (r.t_us - t0) / 1e6 / self.speed <= now - self.t_start  # noqa: E731
        if self.i < len(self.records) and not due(self.records[self.i]):
            wait = (self.records[self.i].t_us - t0) / 1e6 / self.speed - (now - self.t_start)
            time.sleep(max(0.0, min(timeout_s, wait)))
            now = time.monotonic()
        out = []
        while self.i < len(self.records) and len(out) < max_messages and due(self.records[self.i]):
            m = self.records[self.i].msg
            self.i += 1
            if m.get_type() == "BAD_DATA":
                continue
            self.stats.packets += 1
            if self.seq.accept(m, message_time_s(m)):
                self.stats.received[m.get_type()] += 1
                out.append(m)
        self.ended = self.i >= len(self.records)
        return out

    def close(self) -> None:
        pass


def open_source(spec: str, *, speed: float = 1.0, baud: int = 57600):
    """A ``TlogSource`` for an existing ``.tlog`` path, else a live ``MavlinkSource``."""
    p = Path(spec)
    if spec.lower().endswith(".tlog") or (p.is_file() and ":" not in spec):
        return TlogSource(p, speed=speed)
    return MavlinkSource(spec, baud=baud)


# ----------------------------------------------------------------------------- sender

@dataclass(frozen=True)
class FaultPlan:
    """Link faults to inject while sending: drop a fraction of packets, duplicate or
    swap some, send a garbage datagram every ``garbage_every`` packets, and go silent
    for ``silence_s`` (start, duration) seconds of log time. Seeded: reproducible."""

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    garbage_every: int = 0
    silence_s: tuple[float, float] | None = None
    seed: int = 0


def send_tlog(path: str | Path, to: str = "udpout:127.0.0.1:14550", *, speed: float = 1.0,
              faults: FaultPlan | None = None, max_wall_s: float | None = None) -> dict:
    """Send a tlog's MAVLink packets (the original bytes) with their recorded timing
    divided by ``speed``. Returns counts: ``packets`` sent, ``bytes``, ``skipped``
    (loss / silence), ``duplicated``, ``garbage``, ``wall_s``."""
    from pymavlink import mavutil

    if not speed > 0:
        raise field_error("speed", f"expected > 0, got {speed}")
    path = Path(path)
    if not path.is_file():
        raise file_error(path, "no such telemetry file")
    fr = mv.frame_tlog(path.read_bytes())
    if not fr.records:
        raise file_error(path, "not a MAVLink telemetry log (.tlog): no valid record found")
    if fr.truncated_at is not None:
        log.warning("%s: truncated at byte %d; sending the %d good records", path, fr.truncated_at, len(fr.records))
    dest = to.strip()
    try:
        with contextlib.redirect_stdout(sys.stderr):
            out = mavutil.mavlink_connection(dest, input=False, dialect="all")
    except Exception as e:
        raise RangebenchError(f"{dest}: cannot open the MAVLink link to send ({e})") from None
    f = faults or FaultPlan()
    rng = np.random.default_rng(f.seed)
    t0 = fr.records[0].t_us
    packets = [(r.t_us, bytes(r.msg.get_msgbuf())) for r in fr.records]
    if f.reorder:
        for k in range(len(packets) - 1):
            if rng.random() < f.reorder:  # swap payloads, keep the schedule
                (ta, a), (tb, b) = packets[k], packets[k + 1]
                packets[k], packets[k + 1] = (ta, b), (tb, a)
    sent = nbytes = skipped = dup = garbage = 0
    start = time.monotonic()
    for k, (t_us, buf) in enumerate(packets):
        t_rel = (t_us - t0) / 1e6
        wait = t_rel / speed - (time.monotonic() - start)
        if wait > 0:
            time.sleep(wait)
        if max_wall_s is not None and time.monotonic() - start > max_wall_s:
            break
        if f.garbage_every and k % f.garbage_every == f.garbage_every - 1:
            out.write(rng.bytes(int(rng.integers(5, 40))))
            garbage += 1
        if f.silence_s is not None and f.silence_s[0] <= t_rel < f.silence_s[0] + f.silence_s[1]:
            skipped += 1
            continue
        if f.loss and rng.random() < f.loss:
            skipped += 1
            continue
        out.write(buf)
        sent += 1
        nbytes += len(buf)
        if f.duplicate and rng.random() < f.duplicate:
            out.write(buf)
            dup += 1
    wall = time.monotonic() - start
    out.close()
    return {"file": str(path), "to": dest, "speed": speed, "records": len(packets), "packets": sent, "bytes": nbytes,
            "skipped": skipped, "duplicated": dup, "garbage": garbage, "wall_s": wall}


class LiveFeed:
    """Messages from a source filed into a ``StreamSet`` on the sender's clock, with the
    link state kept up to date.

    Components keep their own boot clocks (a gimbal boots on its own). A component whose
    first message time differs from the autopilot's latest time by more than
    ``clock_match_s`` is mapped onto the autopilot clock through arrival time; otherwise
    (as in logs written by ``write_tlog``) its times are used as they are.
    """

    def __init__(self, source, *, stale_after_s: float = STALE_AFTER_S, lost_after_s: float = LOST_AFTER_S,
                 clock_match_s: float = 1.0, height_source: str = "auto"):
        from rangebench.telemetry.streams import StreamSet

        self.source = source
        self.streams = StreamSet(height_source)
        self.link = LinkState(time.monotonic(), stale_after_s, lost_after_s)
        self.clock_match_s = clock_match_s
        self._offset: dict[tuple[int, int], float] = {}
        self._ref: tuple[int, int] | None = None  # component that sends GLOBAL_POSITION_INT
        self._ref_latest: tuple[float, float] | None = None  # (sender time, arrival) of its newest message
        self.last_packet_wall: float | None = None
        self.first_packet_wall: float | None = None
        self._pos_arrival: dict[float, float] = {}  # position time -> wall time it arrived
        self._systime: dict[tuple[int, int], dict] = {}  # per component: boot epoch, recent SYSTEM_TIMEs

    def _refine(self, key, m, t: float) -> float:
        """Sub-millisecond sender time from SYSTEM_TIME: a message whose ``time_boot_ms``
        equals that of a SYSTEM_TIME just seen gets ``time_unix_usec`` minus the
        component's boot epoch (whole ms), when that agrees with ``time_boot_ms`` to
        0.5 ms; components without SYSTEM_TIME use their system's. Logs from
        ``write_tlog`` then replay on exactly their offline times."""
        st = self._systime.get(key)
        if m.get_type() == "SYSTEM_TIME" and m.time_unix_usec > 0:
            if st is None:
                epoch_us = int(round((m.time_unix_usec - m.time_boot_ms * 1000) / 1000.0)) * 1000
                st = self._systime[key] = {"epoch_us": epoch_us, "recent": {}}
            st["recent"][m.time_boot_ms] = m.time_unix_usec
            if len(st["recent"]) > 64:
                st["recent"].pop(next(iter(st["recent"])))
        if st is None:  # a component without SYSTEM_TIME (a gimbal): its system's autopilot table
            st = next((v for k, v in self._systime.items() if k[0] == key[0]), None)
        tb = getattr(m, "time_boot_ms", None)
        if st is None or tb is None or tb not in st["recent"]:
            return t
        refined = (st["recent"][tb] - st["epoch_us"]) / 1e6
        return refined if abs(refined - tb / 1000.0) < 0.0005 else t

    def settled(self, t_pos: float, settle_s: float = 0.3) -> bool:
        """Whether the sample at position time ``t_pos`` is complete: a newer message
        has arrived (a sender emits in time order), or ``settle_s`` has passed since the
        position arrived (the messages of one sample travel together; what has not come
        by then was lost). This also ends the wait at the end of a stream."""
        if self.streams.newest_t > t_pos:
            return True
        arrived = self._pos_arrival.get(t_pos)
        return arrived is not None and time.monotonic() - arrived >= settle_s

    @property
    def latest_t_s(self) -> float | None:
        return self.streams.pos.t[-1] if len(self.streams.pos) else None

    def pump(self, timeout_s: float = 0.05) -> int:
        """Receive what is there (waiting up to ``timeout_s``); returns the number of new messages."""
        before = self.source.stats.packets
        msgs = self.source.poll(timeout_s)
        now = time.monotonic()
        for m in msgs:
            t = message_time_s(m)
            if t is None:
                continue
            key = (m.get_srcSystem(), m.get_srcComponent())
            t = self._refine(key, m, t)
            if self._ref is None and m.get_type() == "GLOBAL_POSITION_INT":
                self._ref = key
            if key == self._ref:
                self._ref_latest = (t, now)
                off = 0.0
            else:
                if key not in self._offset:
                    if self._ref_latest is None:
                        continue  # cannot place it on the autopilot clock yet
                    ref_t = self._ref_latest[0] + (now - self._ref_latest[1])
                    self._offset[key] = 0.0 if abs(ref_t - t) <= self.clock_match_s else ref_t - t
                off = self._offset[key]
            self.streams.add(t + off, m)
            if m.get_type() == "GLOBAL_POSITION_INT":
                self._pos_arrival.setdefault(t + off, now)
        got = self.source.stats.packets > before
        if got:
            self.last_packet_wall = now
            if self.first_packet_wall is None:
                self.first_packet_wall = now
        self.link.update(now, got, self.latest_t_s)
        return len(msgs)
