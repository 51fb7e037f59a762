"""Shared test builders (moved out of the test modules, so no test imports another)."""

from __future__ import annotations

from rangebench.telemetry import mavlink as mv
from rangebench.telemetry.hostile import repack


def with_fields(buf: bytes, edits: list[tuple[str, int, str, object]]) -> bytes:
    """Tlog bytes where the k-th message of a type gets a field value, re-packed with a
    valid checksum: ``edits`` = [(type, k, field, value)]."""
    fr = mv.frame_tlog(buf)
    seen: dict[str, int] = {}
    out = bytearray()
    for r in fr.records:
        typ = r.msg.get_type()
        k = seen[typ] = seen.get(typ, -1) + 1
        pkt = bytes(r.msg.get_msgbuf())
        for t_, k_, field, value in edits:
            if t_ == typ and k_ == k:
                m = mv.new_decoder().decode(bytearray(pkt))
                setattr(m, field, value)
                pkt = repack(m)
        out += mv.tlog_record(r.t_us, pkt)
    return bytes(out)

