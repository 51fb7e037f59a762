"""Fuzz the telemetry parsers with hostile-but-valid input and report crashes and hangs.

    .venv/bin/python scripts/fuzz_telemetry.py               # 10,000 cases per parser
    .venv/bin/python scripts/fuzz_telemetry.py --cases 500 --json

Parsers: ``tlog`` (checksum-valid packets re-packed with hostile field values, plus
flipped bytes, through the reader that ``telemetry info``, ``scenes`` and ``place``
use), ``srt`` (DJI subtitles with overflowing numbers and damaged structure),
``srt-dialects`` (subtitles mixed from every DJI dialect in one file, with N/A, 1e999,
lost brackets and time lines, CRLF, BOM, cut ends, read as is, with a user-given height
or a ground altitude) and ``live`` (the UDP datagram scanner and the live stream filing
of replay, fed hostile packets and garbage). A case passes when it gives a log or one ``RangebenchError``
line; a crash is any other exception, a hang a case that takes longer than
``--hang-s``. Case ``k`` of a parser is seeded with ``k``: a crash is reproduced with
``--only PARSER --first K --cases 1``.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
import traceback
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from rangebench.errors import RangebenchError  # noqa: E402
from rangebench.telemetry import encode_tlog, parse_srt  # noqa: E402
from rangebench.telemetry import mavlink as mv  # noqa: E402
from rangebench.telemetry.hostile import dialect_srt, mutate_srt, mutate_tlog  # noqa: E402
from rangebench.telemetry.streams import StreamSet  # noqa: E402
from rangebench.telemetry.tlog import records_to_log  # noqa: E402
from rangebench.types import TelemetrySample  # noqa: E402


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


def base_tlog() -> bytes:
    """2 s of a realistic flight (position, attitude, gimbal, terrain) at 10 Hz."""
    return encode_tlog([TelemetrySample(t_s=i * 0.1, lat_deg=47.3769 + 1e-5 * i, lon_deg=8.5417 - 1e-5 * i,
                                        rel_alt_m=40.0 + 0.2 * i, roll_rad=0.01, pitch_rad=-0.02, yaw_rad=0.3,
                                        gimbal_q_wxyz=(0.7071, 0.0, -0.7071, 0.0), terrain_alt_m=38.0)
                        for i in range(20)])


BASE_SRT = "\n\n".join(
    f"{i + 1}\n00:00:{i // 30:02d},{(i % 30) * 33:03d} --> 00:00:{(i + 1) // 30:02d},{((i + 1) % 30) * 33:03d}\n"
    f'<font size="28">FrameCnt: {i + 1}, DiffTime: 33ms\n'
    f"[iso: 100] [shutter: 1/1000.0] [fnum: 2.8] [ev: 0] [focal_len: 24.00] [latitude: {47.3769 + i * 1e-5:.6f}] "
    f"[longitude: 8.541700] [rel_alt: {40 + i * 0.1:.3f} abs_alt: 450.000] "
    f"[gb_yaw: 10.0 gb_pitch: -45.0 gb_roll: 0.0]</font>" for i in range(12)) + "\n"


def case_tlog(buf: bytes, rng: np.random.Generator) -> None:
    data = bytearray(mutate_tlog(buf, rng))
    if rng.random() < 0.2:  # some raw byte damage on top
        for k in rng.integers(0, len(data), size=int(rng.integers(1, 6))):
            data[int(k)] = int(rng.integers(256))
    fr = mv.frame_tlog(bytes(data))
    if not fr.records:
        return
    log = records_to_log(fr.records, path=None)
    json.dumps(log.summary(), allow_nan=False)


def case_srt(text: str, rng: np.random.Generator) -> None:
    for _ in range(int(rng.integers(1, 4))):
        text = mutate_srt(text, rng)
    log = parse_srt(text, "fuzz.SRT")
    json.dumps(log.summary(), allow_nan=False)


def case_srt_dialects(_: str, rng: np.random.Generator) -> None:
    """Subtitles mixed from every DJI dialect with hostile values, then mutated; read
    as is, with a user-given height and with a ground altitude."""
    text = dialect_srt(rng)
    if rng.random() < 0.5:
        text = mutate_srt(text, rng)
    kw = [{}, {"altitude_m": 50.0}, {"ground_alt_m": 210.0}][int(rng.integers(3))]
    log = parse_srt(text, "fuzz.SRT", **kw)
    json.dumps(log.summary(), allow_nan=False)
    assert all(np.isfinite([s.t_s, s.lat_deg, s.lon_deg, s.rel_alt_m]).all() for s in log.samples)
    assert all(b.t_s >= a.t_s for a, b in zip(log.samples, log.samples[1:]))


def case_live(buf: bytes, rng: np.random.Generator) -> None:
    """Hostile packets as UDP datagrams, with garbage datagrams between, through the
    scanner and the live stream filing (what ``replay`` does with a live link)."""
    from rangebench.telemetry.live import message_time_s

    data = mutate_tlog(buf, rng, max_messages=6)
    dec = mv.new_decoder()
    streams = StreamSet()
    for r in mv.frame_tlog(data).records:
        datagram = bytes(r.msg.get_msgbuf())
        if rng.random() < 0.1:
            datagram = rng.bytes(int(rng.integers(1, 60))) + datagram
        scan, _ = mv.scan_packets(dec, datagram, final=True)
        for m in scan.messages:
            t = message_time_s(m)
            if t is not None:
                streams.add(t, m)
    samples = streams.samples()
    json.dumps(streams.bad.to_dict(), allow_nan=False)
    assert all(np.isfinite([s.lat_deg, s.lon_deg, s.rel_alt_m, s.yaw_rad]).all() for s in samples)


PARSERS = ("tlog", "srt", "srt-dialects", "live")


def run(parser: str, cases: int, first: int, hang_s: float) -> dict:
    fn = {"tlog": case_tlog, "srt": case_srt, "srt-dialects": case_srt_dialects, "live": case_live}[parser]
    inp = BASE_SRT if parser.startswith("srt") else base_tlog()
    crashes: Counter = Counter()
    examples: dict[str, int] = {}
    hangs: list[int] = []
    one_line = ok = 0
    t0 = time.monotonic()
    signal.signal(signal.SIGALRM, _alarm)
    for k in range(first, first + cases):
        rng = np.random.default_rng([17, k])
        signal.setitimer(signal.ITIMER_REAL, hang_s)
        try:
            fn(inp, rng)
            ok += 1
        except RangebenchError as e:
            assert "\n" not in str(e)
            one_line += 1
        except Hang:
            hangs.append(k)
        except Exception as e:  # a crash: what and where
            tb = traceback.extract_tb(e.__traceback__)[-1]
            key = f"{type(e).__name__} at {Path(tb.filename).name}:{tb.lineno}"
            crashes[key] += 1
            examples.setdefault(key, (k, str(e)[:100]))
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
    return {"parser": parser, "cases": cases, "ok": ok, "one_line_errors": one_line,
            "crashes": sum(crashes.values()), "hangs": len(hangs), "wall_s": round(time.monotonic() - t0, 1),
            "crash_kinds": [{"what": w, "n": n, "first_case": examples[w][0], "message": examples[w][1]}
                            for w, n in crashes.most_common()],
            "hang_cases": hangs[:20]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--only", choices=PARSERS)
    ap.add_argument("--hang-s", type=float, default=5.0, help="a case slower than this is a hang")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    logging.disable(logging.WARNING)  # the readers' warnings about skipped values, once per case
    results = [run(p, a.cases, a.first, a.hang_s) for p in ((a.only,) if a.only else PARSERS)]
    if a.json:
        print(json.dumps({"results": results}))
    else:
        for r in results:
            print(f"{r['parser']:>12}: {r['cases']} cases, {r['ok']} parsed, {r['one_line_errors']} one-line errors, "
                  f"{r['crashes']} crashes, {r['hangs']} hangs ({r['wall_s']} s)")
            for c in r["crash_kinds"]:
                print(f"       {c['n']} x {c['what']} (first case {c['first_case']}: {c['message']})")
    return 1 if any(r["crashes"] or r["hangs"] for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
