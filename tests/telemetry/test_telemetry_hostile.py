"""Hostile-but-valid telemetry: checksum-valid MAVLink packets with impossible field
values, DJI subtitles with overflowing numbers, garbage on a live link. Every reader
skips and counts what it cannot use and never stops with a traceback."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rangebench.errors import RangebenchError
from rangebench.telemetry import encode_tlog, parse_srt, read_tlog, write_tlog
from rangebench.telemetry import mavlink as mv
from rangebench.telemetry.hostile import mutate_srt, mutate_tlog
from rangebench.telemetry.tlog import records_to_log
from rangebench.types import TelemetrySample
from tests.helpers.cli import ROOT, run_cli
from tests.helpers.mavlink_bytes import with_fields


def _samples(n=20, dt=0.1):
    return [TelemetrySample(t_s=i * dt, lat_deg=47.3769 + 1e-5 * i, lon_deg=8.5417, rel_alt_m=40.0 + 0.1 * i,
                            yaw_rad=0.2, gimbal_q_wxyz=(0.7071, 0.0, -0.7071, 0.0), terrain_alt_m=38.0)
            for i in range(n)]


def test_hostile_values_are_skipped_counted_and_named(tmp_path):
    buf = with_fields(encode_tlog(_samples()), [("ATTITUDE", 3, "yaw", math.inf),
                                                ("GLOBAL_POSITION_INT", 5, "lat", 2**31 - 1),
                                                ("GIMBAL_DEVICE_ATTITUDE_STATUS", 7, "q", [math.nan, 0, 0, 1])])
    p = tmp_path / "hostile.tlog"
    p.write_bytes(buf)
    log = read_tlog(p)
    assert log.bad_values["count"] == 3
    assert [(b["message"], b["field"]) for b in log.bad_values["first"]] == [
        ("ATTITUDE", "yaw"), ("GLOBAL_POSITION_INT", "lat"), ("GIMBAL_DEVICE_ATTITUDE_STATUS", "q")]
    assert log.bad_values["first"][0]["value"] == "inf" and log.bad_values["first"][0]["t_s"] == pytest.approx(0.3)
    assert log.bad_values["first"][1]["value"] == pytest.approx(214.7483647)
    assert len(log.samples) == 19  # the position at t = 0.5 s is gone, nothing else
    assert 0.5 not in [round(s.t_s, 6) for s in log.samples]
    assert all(math.isfinite(s.yaw_rad) and s.yaw_rad == pytest.approx(0.2, abs=1e-6) for s in log.samples)
    r = run_cli("telemetry", "info", p, "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["bad_values"]["count"] == 3 and info["n_samples"] == 19
    assert "3 message(s) with impossible values" in r.stderr


def test_no_good_position_is_one_line(tmp_path):
    n = 6
    buf = with_fields(encode_tlog(_samples(n)), [("GLOBAL_POSITION_INT", k, "lon", -2**31) for k in range(n)])
    p = tmp_path / "allbad.tlog"
    p.write_bytes(buf)
    r = run_cli("telemetry", "info", p)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines[-1] == (f"error: {p}: no usable position: {n} message(s) had impossible values and were skipped "
                         f"(first: GLOBAL_POSITION_INT.lon = -214.7483648 at t=0.000 s); the rest have no GPS fix")


SRT = """1
00:00:00,000 --> 00:00:00,033
<font size="28">FrameCnt: 1, DiffTime: 33ms
[iso: 100] [latitude: 47.376900] [longitude: 8.541700] [rel_alt: 40.000 abs_alt: 450.000] [gb_yaw: 10.0 gb_pitch: -45.0 gb_roll: 0.0]</font>

2
00:00:00,033 --> 00:00:00,066
<font size="28">FrameCnt: 1e999, DiffTime: 33ms
[iso: 100] [latitude: 47.376910] [longitude: 8.541700] [rel_alt: 40.100 abs_alt: 450.100] [gb_yaw: 10.0 gb_pitch: -45.0 gb_roll: 0.0]</font>

3
00:00:00,066 --> 00:00:00,100
<font size="28">FrameCnt: 3, DiffTime: 33ms
[iso: 100] [latitude: 47.376920] [longitude: 8.541700] [rel_alt: 40.200 abs_alt: 450.200] [gb_yaw: 10.0 gb_pitch: -45.0 gb_roll: 0.0]</font>
"""


def test_srt_overflowing_frame_counter_is_skipped_and_counted():
    log = parse_srt(SRT, "f.SRT")
    assert len(log.samples) == 2 and log.frame_numbers == [1, 3]
    assert log.bad_values == {"count": 1, "first": [{"message": "subtitle 2", "field": "framecnt", "value": "inf",
                                                     "t_s": pytest.approx(0.033)}]}


def test_srt_all_subtitles_bad_is_one_line(tmp_path):
    p = tmp_path / "bad.SRT"
    p.write_text(SRT.replace("latitude: 47.3769", "latitude: 1e999"))
    r = run_cli("telemetry", "info", p)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines()[-1] == (f"error: {p}: no usable subtitles: all 3 had impossible values "
                                                 f"(first: subtitle 1.latitude = inf at t=0.000 s)")


def test_live_scanner_takes_no_packet_from_garbage():
    """944 random datagrams (as the fault sender makes them) give no packet; a real packet
    inside garbage is still found."""
    rng = np.random.default_rng(17)
    dec = mv.new_decoder()
    found = 0
    garbage = 0
    for _ in range(944):
        data = rng.bytes(int(rng.integers(5, 40)))
        data = bytes([0xFD if rng.random() < 0.5 else 0xFE]) + data  # every datagram starts like a packet
        scan, _ = mv.scan_packets(dec, data, final=True)
        found += len(scan.messages)
        garbage += scan.bad_stretches
    assert found == 0 and garbage == 944
    real = bytes(mv.frame_tlog(encode_tlog(_samples(2))).records[3].msg.get_msgbuf())
    scan, _ = mv.scan_packets(dec, b"\xfd\x05garbage" + real + b"\xfe\x01junk", final=True)
    assert [m.get_type() for m in scan.messages] == [mv.frame_tlog(encode_tlog(_samples(2))).records[3].msg.get_type()]
    assert scan.bad_stretches == 2


def test_live_replay_runs_through_hostile_packets(tmp_path):
    """A live UDP link carrying packets with yaw = inf and lat = 214.7 deg: the replay keeps
    going, places every frame and names the bad values in replay.json."""
    from rangebench.telemetry.live import send_tlog
    from tests.helpers.replay import flight, free_port, make_run, wait_bound

    clean = write_tlog(tmp_path / "clean.tlog", flight(2.0))
    run = make_run(tmp_path / "run", clean, n_frames=25)
    hostile = tmp_path / "hostile.tlog"
    hostile.write_bytes(with_fields(clean.read_bytes(), [("ATTITUDE", 10, "yaw", math.inf),
                                                         ("GLOBAL_POSITION_INT", 20, "lat", 2**31 - 1)]))
    (run / "replay.json").write_text('{"old": true}')
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "rangebench.commands.cli", "replay", "--run", str(run), "--telemetry",
                             f"udpin:127.0.0.1:{port}", "--until-s", "30", "--idle-end-s", "2", "--json"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_bound(port)
        send_tlog(hostile, f"udpout:127.0.0.1:{port}", speed=2.0)
        out, err = proc.communicate(timeout=40)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    res = json.loads(out)
    assert res["bad_values"]["count"] == 2
    assert {(b["message"], b["field"]) for b in res["bad_values"]["first"]} == {("ATTITUDE", "yaw"),
                                                                                ("GLOBAL_POSITION_INT", "lat")}
    assert res["frames"]["placed"] == 25
    assert json.loads((run / "replay.json").read_text())["bad_values"]["count"] == 2


# ----------------------------------------------------------------------------- property-based fuzzing

_BASE = encode_tlog(_samples(8))
_BASE_RECORDS = mv.frame_tlog(_BASE).records
_FIELD_TYPES = {(r.msg.get_type(), f): t for r in _BASE_RECORDS for f, t in zip(r.msg.fieldnames, r.msg.fieldtypes)}
_TARGETS = sorted(k for k in _FIELD_TYPES if k[0] in ("GLOBAL_POSITION_INT", "ATTITUDE", "ALTITUDE",
                                                       "GIMBAL_DEVICE_ATTITUDE_STATUS", "SYSTEM_TIME"))
_INT = {"int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1), "int16_t": (-2**15, 2**15 - 1),
        "uint16_t": (0, 2**16 - 1), "uint8_t": (0, 255), "uint64_t": (0, 2**64 - 1), "int8_t": (-128, 127)}


@st.composite
def hostile_edit(draw):
    typ, field = draw(st.sampled_from(_TARGETS))
    ftype = _FIELD_TYPES[(typ, field)]
    k = draw(st.integers(0, 7))
    if ftype == "float":
        value = draw(st.floats(width=32, allow_nan=True, allow_infinity=True))
        if field == "q":
            value = [draw(st.floats(width=32)) for _ in range(4)]
    else:
        lo, hi = _INT[ftype]
        value = draw(st.integers(lo, hi))
    return (typ, k, field, value)


def _read_or_one_line(buf: bytes) -> None:
    try:
        log = records_to_log(mv.frame_tlog(buf).records, path=None)
    except RangebenchError as e:
        assert "\n" not in str(e)
        return
    assert log.samples and all(math.isfinite(s.yaw_rad) and -90 <= s.lat_deg <= 90 for s in log.samples)
    json.dumps(log.summary())  # the report is JSON (no inf/NaN floats)
    assert log.bad_values["count"] <= len(_BASE_RECORDS)


FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FUZZ_SLOW = settings(max_examples=3000, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(st.lists(hostile_edit(), min_size=1, max_size=4))
def test_fuzz_tlog_reader_hostile_fields(edits):
    _read_or_one_line(with_fields(_BASE, edits))


@pytest.mark.slow
@FUZZ_SLOW
@given(st.lists(hostile_edit(), min_size=1, max_size=8))
def test_fuzz_tlog_reader_hostile_fields_long(edits):
    _read_or_one_line(with_fields(_BASE, edits))


def _parse_or_one_line(text: str) -> None:
    try:
        log = parse_srt(text, "f.SRT")
    except RangebenchError as e:
        assert "\n" not in str(e)
        return
    assert log.samples and all(math.isfinite(s.t_s) and -90 <= s.lat_deg <= 90 for s in log.samples)
    json.dumps(log.summary())


_SRT_NUMBER = st.one_of(st.sampled_from(["1e999", "-1e999", "nan", "9" * 400, "1e-999", "-0", "91", "360.5"]),
                        st.floats(allow_nan=False).map(repr), st.integers().map(str))


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 10**6), _SRT_NUMBER), min_size=1, max_size=5))
def test_fuzz_srt_hostile_numbers(edits):
    import re

    nums = list(re.finditer(r"[-+]?\d+(?:\.\d+)?", SRT))
    text = SRT
    for k, v in sorted({k % len(nums): v for k, v in edits}.items(), reverse=True):  # back to front
        m = nums[k]
        text = text[:m.start()] + v + text[m.end():]
    _parse_or_one_line(text)


@FUZZ
@given(st.text(max_size=400))
def test_fuzz_srt_any_text(text):
    _parse_or_one_line(text)


@pytest.mark.slow
@FUZZ_SLOW
@given(st.integers(0, 2**32 - 1))
def test_fuzz_srt_mutations_long(seed):
    text = SRT
    rng = np.random.default_rng(seed)
    for _ in range(int(rng.integers(1, 4))):
        text = mutate_srt(text, rng)
    _parse_or_one_line(text)


def test_seeded_mutations_reproduce():
    a = mutate_tlog(_BASE, np.random.default_rng(5))
    assert a == mutate_tlog(_BASE, np.random.default_rng(5)) and a != _BASE
    assert mutate_srt(SRT, np.random.default_rng(5)) == mutate_srt(SRT, np.random.default_rng(5))


@pytest.mark.parametrize("first", [0, 100])
def test_fuzz_srt_dialects_mixed_and_hostile(first):
    """Subtitles mixed from every DJI dialect with N/A, 1e999, lost brackets, cut ends
    (``hostile.dialect_srt``): a log with finite, time-ordered samples or one line."""
    from rangebench.telemetry.hostile import dialect_srt

    for k in range(first, first + 100):
        text = dialect_srt(np.random.default_rng([17, k]))
        _parse_or_one_line(text)
        try:
            log = parse_srt(text, "f.SRT", altitude_m=50.0)
        except RangebenchError:
            continue
        assert all(b.t_s >= a.t_s for a, b in zip(log.samples, log.samples[1:]))
        assert {s.rel_alt_m for s in log.samples} == {50.0}
