"""MAVLink tlog write/read round trip, sync, DJI SRT and bad-input handling."""

import json
import math

import numpy as np
import pytest

from rangebench import camera
from rangebench.errors import RangebenchError
from rangebench.telemetry import (
    encode_tlog,
    load_telemetry,
    parse_srt,
    poses_for_frames,
    quantize_sample,
    read_tlog,
    write_tlog,
)
from rangebench.telemetry import mavlink as mv
from rangebench.types import TelemetrySample
from tests.helpers.cli import run_cli

REF = camera.GeoReference(47.3769, 8.5417)


def _flight(n=40, dt=0.1, earth=True, terrain=None, seed=0):
    """A short oblique pass: drone flying north-east, gimbal 45 deg down."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        yaw = 0.3 + 0.01 * i
        R = camera.camera_R_from_angles(0.0, math.radians(-45 + 0.1 * i), yaw if earth else 0.05)
        out.append(TelemetrySample(
            t_s=i * dt, lat_deg=REF.lat_deg + 2e-6 * i, lon_deg=REF.lon_deg + 3e-6 * i,
            rel_alt_m=40.0 + 0.05 * i, roll_rad=float(rng.normal(0, 0.02)), pitch_rad=float(rng.normal(0, 0.02)),
            yaw_rad=yaw, gimbal_q_wxyz=tuple(camera.gimbal_quaternion_from_camera_R(R)),
            gimbal_yaw_in_earth_frame=earth, terrain_alt_m=terrain))
    return out


def test_roundtrip_exact_field_values(tmp_path):
    s = TelemetrySample(t_s=0.0, lat_deg=47.1234567, lon_deg=8.7654321, rel_alt_m=40.123, roll_rad=0.01,
                        pitch_rad=-0.02, yaw_rad=1.5, gimbal_q_wxyz=(0.7071, 0.0, -0.7071, 0.0), terrain_alt_m=38.25)
    s2 = TelemetrySample(t_s=0.25, lat_deg=47.1234568, lon_deg=8.7654322, rel_alt_m=40.5, yaw_rad=-3.0,
                         gimbal_q_wxyz=(1.0, 0.0, 0.0, 0.0), gimbal_yaw_in_earth_frame=False, terrain_alt_m=39.0)
    p = write_tlog(tmp_path / "a.tlog", [s, s2])
    # pymavlink's own reader sees the same bytes: fields as MAVLink integers / floats.
    from pymavlink import mavutil
    m = mavutil.mavlink_connection(str(p))
    got = {}
    while (msg := m.recv_match()) is not None:
        got.setdefault(msg.get_type(), []).append(msg)
    gp = got["GLOBAL_POSITION_INT"][0]
    assert (gp.lat, gp.lon, gp.relative_alt, gp.hdg, gp.time_boot_ms) == (471234567, 87654321, 40123, 8594, 0)
    assert got["GLOBAL_POSITION_INT"][1].time_boot_ms == 250
    assert got["ATTITUDE"][0].yaw == pytest.approx(1.5, abs=1e-7)
    g0, g1 = got["GIMBAL_DEVICE_ATTITUDE_STATUS"]
    assert g0.get_srcComponent() == 154 and gp.get_srcSystem() == 1 and gp.get_srcComponent() == 1
    assert g0.flags & mv.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME and g1.flags & mv.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
    assert got["ALTITUDE"][0].altitude_terrain == 38.25
    assert got["SYSTEM_TIME"][1].time_unix_usec == 1_700_000_000_250_000
    assert m.WIRE_PROTOCOL_VERSION == "2.0" or gp.get_msgbuf()[0] == 0xFD
    # Our reader returns exactly the quantised samples.
    log = read_tlog(p)
    assert log.samples == [quantize_sample(s), quantize_sample(s2)]
    assert log.samples[0].lat_deg == 47.1234567 and log.samples[1].t_s == 0.25
    assert log.samples[1].gimbal_yaw_in_earth_frame is False
    assert log.messages["GLOBAL_POSITION_INT"] == 2 and log.messages["HEARTBEAT"] == 2  # autopilot + gimbal
    assert log.bad_packets == 0 and log.duration_s == 0.25


def test_roundtrip_many_and_reprojection_4k(tmp_path):
    flight = [quantize_sample(s) for s in _flight(n=31, dt=1 / 30)]
    log = read_tlog(write_tlog(tmp_path / "f.tlog", flight))
    assert log.samples == flight
    cam = camera.intrinsics(3840, 2160, hfov_deg=72)
    poses = poses_for_frames(log, 31, 30.0, REF)
    truth = [camera.pose_from_telemetry(s, REF) for s in flight]
    for p, t in zip(poses, truth):
        g = camera.pixel_to_ground(cam, t, [[1920, 1500], [100, 2100]]).point_m
        uv = camera.project(cam, p, g).uv_px
        assert np.abs(uv - [[1920, 1500], [100, 2100]]).max() < 1e-6


def test_sync_interpolation_and_coverage(tmp_path):
    a = TelemetrySample(t_s=0.0, lat_deg=47.0, lon_deg=8.0, rel_alt_m=40.0, yaw_rad=0.0,
                        gimbal_q_wxyz=tuple(camera.R_to_quat(camera.euler_to_R(0, math.radians(-90), 0))))
    b = TelemetrySample(t_s=1.0, lat_deg=47.0001, lon_deg=8.0, rel_alt_m=50.0, yaw_rad=math.radians(90),
                        gimbal_q_wxyz=tuple(camera.R_to_quat(camera.euler_to_R(0, math.radians(-30), 0))))
    log = read_tlog(write_tlog(tmp_path / "s.tlog", [a, b]))
    m = log.sample_at(0.5)
    assert m.rel_alt_m == pytest.approx(45.0) and m.lat_deg == pytest.approx(47.00005)
    assert m.yaw_rad == pytest.approx(math.radians(45), abs=1e-6)
    _, pitch, _ = camera.R_to_euler(camera.quat_to_R(m.gimbal_q_wxyz))
    assert math.degrees(pitch) == pytest.approx(-60.0, abs=1e-4)
    with pytest.raises(RangebenchError, match=r"s.tlog: telemetry covers 0.00-1.00 s, the clip needs 0.00-1.20 s"):
        poses_for_frames(log, 7, 5.0, REF)
    # a time offset moves frame 0 into the log
    poses = poses_for_frames(log, 3, 4.0, REF, time_offset_s=0.5)
    assert poses[0].position_m[2] == pytest.approx(45.0)
    shifted = load_telemetry(tmp_path / "s.tlog", time_offset_s=0.5)
    assert shifted.start_s == -0.5 and shifted.sample_at(0.0).rel_alt_m == pytest.approx(45.0)


def test_vehicle_frame_gimbal_and_terrain(tmp_path):
    flight = [quantize_sample(s) for s in _flight(n=5, earth=False, terrain=30.0)]
    log = read_tlog(write_tlog(tmp_path / "v.tlog", flight))
    assert log.samples == flight
    pose = poses_for_frames(log, 1, 10.0, REF)[0]
    assert pose.position_m[2] == 30.0  # height above terrain wins over relative altitude
    # vehicle-frame gimbal: camera heading = vehicle yaw + gimbal yaw
    fwd = pose.R_world_from_cam[:, 2]
    heading = math.atan2(fwd[0], fwd[1])
    assert heading == pytest.approx(flight[0].yaw_rad + 0.05, abs=1e-5)


def _records(tmp_path, n=30):
    data = encode_tlog(_flight(n=n))
    return data, [r.offset for r in mv.frame_tlog(data).records]


def test_garbage_between_packets_is_counted(tmp_path):
    data, offs = _records(tmp_path)
    rng = np.random.default_rng(3)
    bad = data[:offs[10]] + rng.bytes(41) + data[offs[10]:offs[50]] + b"\xfd\x09\x00junk" + data[offs[50]:]
    (tmp_path / "g.tlog").write_bytes(bad)
    log = read_tlog(tmp_path / "g.tlog")
    assert log.bad_packets == 2
    assert log.messages["GLOBAL_POSITION_INT"] == 30
    # one flipped byte inside a packet: its CRC fails, that one message is lost
    c = bytearray(data)
    c[offs[5] + 20] ^= 0xFF
    (tmp_path / "c.tlog").write_bytes(bytes(c))
    log = read_tlog(tmp_path / "c.tlog")
    assert log.bad_packets == 1 and sum(log.messages.values()) == len(offs) - 1


@pytest.mark.parametrize("case,match", [
    ("truncated", r"t.tlog: truncated: the record at byte \d+ of \d+ is cut short"),
    ("text", r"t.tlog: not a MAVLink telemetry log"),
    ("empty", r"t.tlog: empty file"),
    ("nopos", r"t.tlog: no position messages \(GLOBAL_POSITION_INT\) among 3 MAVLink messages \(HEARTBEAT x3\)"),
    ("missing", r"t.tlog: no such telemetry file"),
])
def test_bad_tlogs_one_clear_line(tmp_path, case, match):
    data, offs = _records(tmp_path)
    p = tmp_path / "t.tlog"
    if case == "truncated":
        p.write_bytes(data[:-7])
    elif case == "text":
        p.write_text("time,lat,lon\n0,47.1,8.2\n" * 50)
    elif case == "empty":
        p.write_bytes(b"")
    elif case == "nopos":
        enc = mv.new_encoder(1, 1)
        p.write_bytes(b"".join(mv.tlog_record(1_700_000_000_000_000 + k * 10**6,
                                              enc.heartbeat_encode(2, 0, 0, 0, 4).pack(enc)) for k in range(3)))
    with pytest.raises(RangebenchError, match=match):
        read_tlog(p)
    if case in ("truncated", "nopos"):
        r = run_cli("telemetry", "info", p, "--json", timeout=60)
        assert r.returncode == 1 and r.stdout == ""
        assert r.stderr.strip().splitlines()[-1].startswith(f"error: {p}:") and "Traceback" not in r.stderr


SRT_NEW = """1
00:00:00,000 --> 00:00:00,033
<font size="28">FrameCnt: 1, DiffTime: 33ms
2023-06-10 12:00:00.123
[iso: 100] [shutter: 1/1000.0] [fnum: 2.8] [ev: 0] [focal_len: 24.00] [latitude: 47.376900] [longitude: 8.541700] [rel_alt: 40.000 abs_alt: 450.000] </font>

2
00:00:00,033 --> 00:00:00,066
<font size="28">FrameCnt: 2, DiffTime: 33ms
2023-06-10 12:00:00.156
[iso: 100] [focal_len: 24.00] [latitude : 47.376910] [longtitude : 8.541710] [rel_alt: 40.500 abs_alt: 450.500] [gb_yaw: 90.0 gb_pitch: -45.0 gb_roll: 0.0] </font>
"""

SRT_OLD = """1
00:00:00,000 --> 00:00:01,000
HOME(8.5400,47.3700) 2017.08.05 14:11:51
GPS(8.541700,47.376900,19) BAROMETER:30.2
ISO:100 Shutter:60 EV:0 Fnum:F2.2

2
00:00:01,000 --> 00:00:02,000
HOME(8.5400,47.3700) 2017.08.05 14:11:52
GPS(8.541800,47.377000,19) BAROMETER:31.2
"""


def test_dji_srt_variants(tmp_path):
    log = parse_srt(SRT_NEW, "a.SRT")
    assert [s.t_s for s in log.samples] == [0.0, 0.033]
    assert log.samples[1].lat_deg == 47.37691 and log.samples[1].lon_deg == 8.54171
    assert log.samples[1].rel_alt_m == 40.5 and log.frame_numbers == [1, 2] and log.focal_len_mm == [24.0, 24.0]
    assert log.samples[0].gimbal_q_wxyz is None
    fwd = camera.pose_from_telemetry(log.samples[1], REF).R_world_from_cam[:, 2]
    assert math.degrees(math.atan2(fwd[0], fwd[1])) == pytest.approx(90.0, abs=1e-6)
    assert math.degrees(math.asin(fwd[2])) == pytest.approx(-45.0, abs=1e-6)
    old = parse_srt(SRT_OLD, "b.SRT")
    assert old.samples[1].lon_deg == 8.5418 and old.samples[1].lat_deg == 47.377 and old.samples[1].rel_alt_m == 31.2
    mini = parse_srt("1\n00:00:01,000 --> 00:00:02,000\nF/2.8, SS 1000, ISO 100, EV 0, GPS (8.5417, 47.3769, 19), "
                     "D 12.3m, H 40.5m, H.S 0.0m/s, V.S 0.0m/s\n", "m.SRT")
    assert (mini.samples[0].t_s, mini.samples[0].lat_deg, mini.samples[0].rel_alt_m) == (1.0, 47.3769, 40.5)
    p = tmp_path / "clip.SRT"
    p.write_text(SRT_NEW)
    assert load_telemetry(p).messages == {"SRT": 2}
    info = load_telemetry(p).summary()
    assert info["frame_numbers"] == [1, 2] and info["focal_len_mm"] == [24.0] and info["rel_alt_m"] == [40.0, 40.5]


def test_srt_saved_as_utf16_reads_like_utf8(tmp_path):
    """Subtitle editors on Windows save UTF-16 with a byte-order mark: the same samples."""
    from rangebench.telemetry.srt import read_srt

    (tmp_path / "u8.SRT").write_text(SRT_NEW, encoding="utf-8")
    ref = read_srt(tmp_path / "u8.SRT").samples
    for enc in ("utf-16", "utf-16-be"):
        data = SRT_NEW.encode(enc) if enc == "utf-16" else b"\xfe\xff" + SRT_NEW.encode(enc)
        (tmp_path / f"{enc}.SRT").write_bytes(data)
        assert read_srt(tmp_path / f"{enc}.SRT").samples == ref
    (tmp_path / "cut.SRT").write_bytes(SRT_NEW.encode("utf-16")[:-1])  # an odd byte count: not UTF-16
    with pytest.raises(RangebenchError, match=r"cut\.SRT: not a text subtitle file \(\.SRT\): it is not UTF-16"):
        read_srt(tmp_path / "cut.SRT")


def test_srt_missing_fields(tmp_path):
    """A subtitle without its position is damaged: skipped and counted, the others kept;
    a file where no subtitle has a height is refused in one line."""
    p = tmp_path / "bad.SRT"
    p.write_text(SRT_NEW.replace("[latitude : 47.376910] ", ""))
    log = load_telemetry(p)
    assert len(log.samples) == 1 and log.samples[0].lat_deg == 47.3769
    assert log.bad_values["first"] == [{"message": "subtitle 2", "field": "latitude", "value": "missing",
                                        "t_s": 0.033}]
    p.write_text(SRT_OLD.replace(" BAROMETER:30.2", "").replace(" BAROMETER:31.2", ""))
    with pytest.raises(RangebenchError, match=r"bad.SRT: subtitle 1 \(t=0.000 s\): no height"):
        load_telemetry(p)


def test_info_cli_json(tmp_path):
    flight = _flight(n=21, dt=0.1)
    flight = flight[:10] + [s.__class__(**{**s.__dict__, "t_s": s.t_s + 1.5}) for s in flight[10:]]
    p = write_tlog(tmp_path / "i.tlog", flight)
    r = run_cli("telemetry", "info", p, "--json", timeout=60)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["duration_s"] == pytest.approx(3.5)
    assert info["messages"]["GLOBAL_POSITION_INT"] == 21 and info["messages"]["ATTITUDE"] == 21
    assert info["rel_alt_m"] == [40.0, 41.0]
    assert info["gaps"] == [[pytest.approx(0.9), pytest.approx(2.5)]]
    assert info["bad_packets"] == 0
    assert info["rate_hz"]["GLOBAL_POSITION_INT"] == pytest.approx(20 / 3.5)


def test_reads_a_tlog_that_pymavlink_recorded(tmp_path):
    """A tlog written by pymavlink's own logger (as MAVProxy/ground stations do) from a
    live TCP stream: arrival timestamps, the same messages and values."""
    import threading
    import time

    from pymavlink import mavutil

    from rangebench.telemetry.live import send_tlog

    src = write_tlog(tmp_path / "src.tlog", [quantize_sample(s) for s in _flight(n=20)])
    sock = __import__("socket").socket()
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    conn = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{port}", dialect="all")
    rec = tmp_path / "gcs.tlog"
    conn.setup_logfile(str(rec))
    th = threading.Thread(target=send_tlog, args=(src, f"tcp:127.0.0.1:{port}"), kwargs={"speed": 20}, daemon=True)
    th.start()
    want = sum(read_tlog(src).messages.values())
    got, t0 = 0, time.monotonic()
    while got < want and time.monotonic() - t0 < 10:
        if conn.recv_match(blocking=True, timeout=0.1) is not None:
            got += 1
    th.join(10)
    conn.logfile.close()
    conn.close()
    a, b = read_tlog(src), read_tlog(rec)
    assert b.messages == a.messages and b.bad_packets == 0
    assert [(s.lat_deg, s.lon_deg, s.rel_alt_m) for s in b.samples] == [(s.lat_deg, s.lon_deg, s.rel_alt_m) for s in a.samples]
    # each message has its own arrival time here: the gimbal is interpolated to the
    # position's time, so it stays within one sample's change of the original
    qa, qb = np.array([s.gimbal_q_wxyz for s in a.samples]), np.array([s.gimbal_q_wxyz for s in b.samples])
    assert np.abs(qb - qa).max() <= np.abs(np.diff(qa, axis=0)).max() + 1e-9
    assert 0 < b.duration_s < 1.0  # arrival times at 20x speed of a 1.9 s log


def test_distance_sensor_gives_height_above_terrain(tmp_path):
    enc = mv.new_encoder(1, 1)
    recs = []
    for k in range(3):
        t_us = 1_700_000_000_000_000 + k * 100_000
        for msg in (enc.global_position_int_encode(k * 100, 471234567, 85417000, 0, 40000, 0, 0, 0, 0),
                    enc.distance_sensor_encode(k * 100, 20, 4000, 3550 + k, 0, 0, mv.MAV_SENSOR_ROTATION_PITCH_270, 0),
                    enc.distance_sensor_encode(k * 100, 20, 4000, 999, 0, 1, 0, 0)):  # forward-looking: ignored
            recs.append(mv.tlog_record(t_us, msg.pack(enc)))
            enc.seq = (enc.seq + 1) % 256
    p = tmp_path / "ds.tlog"
    p.write_bytes(b"".join(recs))
    log = read_tlog(p)
    assert [s.terrain_alt_m for s in log.samples] == [35.5, 35.51, 35.52]
    assert [s.rel_alt_m for s in log.samples] == [40.0] * 3
    assert poses_for_frames(log, 1, 10.0, REF)[0].position_m[2] == 35.5
