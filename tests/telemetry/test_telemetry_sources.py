"""Range sensors are data, not height; tlogs whose time goes back or restarts are
reported, not re-sorted. Real MAVLink 2 bytes through pymavlink (``mavlink.py``)."""

from __future__ import annotations

import json

import pytest

from rangebench import camera, protocols
from rangebench.errors import RangebenchError
from rangebench.telemetry import load_telemetry, read_tlog, write_tlog
from rangebench.telemetry import mavlink as mv
from rangebench.types import TelemetrySample
from tests.helpers.cli import run_cli

T0_US = 1_700_000_000_000_000
DOWN, FORWARD = mv.MAV_SENSOR_ROTATION_PITCH_270, 0


def _tlog(path, ranges_cm, *, rel_mm=9100, alt_mm=409100, orientation=DOWN, max_cm=65535, dt_us=100_000):
    """Position (baro height ``rel_mm``) + one DISTANCE_SENSOR per record time (None: no
    sensor message) at 10 Hz."""
    enc = mv.new_encoder(1, 1)
    out = []
    for k, r in enumerate(ranges_cm):
        msgs = [enc.global_position_int_encode(k * 100, 471234567, 85417000, alt_mm + 100 * k, rel_mm, 0, 0, 0, 0)]
        if r is not None:
            msgs.append(enc.distance_sensor_encode(k * 100, 20, max_cm, r, 0, 0, orientation, 0))
        for m in msgs:
            out.append(mv.tlog_record(T0_US + k * dt_us, m.pack(enc)))
            enc.seq = (enc.seq + 1) % 256
    path.write_bytes(b"".join(out))
    return path


def test_rangefinder_at_its_maximum_is_a_no_return_not_a_height(tmp_path):
    log = read_tlog(_tlog(tmp_path / "a.tlog", [905, 65535, 910]))  # 655.35 m: the sensor saw nothing
    assert [s.height_above_ground_m() for s in log.samples] == [9.05, pytest.approx(9.075), 9.1]
    h = log.height
    assert h["rangefinder"] == {"in_range": 2, "no_return": 1, "not_down": 0}
    assert h["no_return_first"] == [{"message": "DISTANCE_SENSOR", "field": "current_distance", "value": 655.35,
                                     "t_s": pytest.approx(0.1)}]
    assert "1 rangefinder no-return reading(s) not used" in h["note"]
    below = read_tlog(_tlog(tmp_path / "b.tlog", [10, 10]))  # under its 20 cm minimum
    assert [s.terrain_alt_m for s in below.samples] == [None, None] and below.height["rangefinder"]["no_return"] == 2


def test_rangefinder_is_height_only_pointing_down_and_agreeing_with_the_barometer(tmp_path):
    far = _tlog(tmp_path / "far.tlog", [3000, 3000])  # 30 m under a drone the barometer puts at 9.1 m
    assert [s.height_above_ground_m() for s in read_tlog(far).samples] == [9.1, 9.1]
    asked = load_telemetry(far, height_source="rangefinder")
    assert [s.height_above_ground_m() for s in asked.samples] == [30.0, 30.0]
    assert asked.height["rule"].endswith("as asked")
    near = read_tlog(_tlog(tmp_path / "near.tlog", [1200, 1250]))  # within 5 m: the ground under the drone
    assert [s.height_above_ground_m() for s in near.samples] == [12.0, 12.5]
    assert "2 of 2 samples from the rangefinder" in near.height["note"]
    fwd = read_tlog(_tlog(tmp_path / "fwd.tlog", [905, 905], orientation=FORWARD))
    assert [s.terrain_alt_m for s in fwd.samples] == [None, None] and fwd.height["rangefinder"]["not_down"] == 2
    assert [s.height_above_ground_m() for s in load_telemetry(far, height_source="baro").samples] == [9.1, 9.1]
    gps = load_telemetry(far, height_source="gps")
    assert [s.height_above_ground_m() for s in gps.samples] == [0.0, pytest.approx(0.1)]
    with pytest.raises(RangebenchError, match=r"height_source rangefinder: no downward DISTANCE_SENSOR reading in "
                                              r"range \(0 no-return, 2 not pointing down\)"):
        load_telemetry(tmp_path / "fwd.tlog", height_source="rangefinder")
    r = run_cli("telemetry", "info", far, "--height-source", "sonar", timeout=60)
    assert r.returncode == 1 and r.stderr.strip().splitlines()[-1] == (
        "error: --height-source: expected one of auto, baro, gps, rangefinder, got 'sonar'")


def flight(n=10, dt=0.1):
    return [TelemetrySample(t_s=k * dt, lat_deg=47.0 + 1e-6 * k, lon_deg=8.0, rel_alt_m=30.0 + 0.1 * k)
            for k in range(n)]


def test_tlog_position_going_back_is_reported_not_resorted(tmp_path):
    from rangebench.telemetry.hostile import repack

    p = write_tlog(tmp_path / "f.tlog", flight())
    fr = mv.frame_tlog(p.read_bytes())
    out = b""
    for r in fr.records:  # the position at 0.7 s stamped 1.5 s earlier
        t = r.t_us - 1_500_000 if (r.msg.get_type() == "GLOBAL_POSITION_INT" and r.t_us == T0_US + 700_000) else r.t_us
        out += mv.tlog_record(t, repack(r.msg))
    p.write_bytes(out)
    log = read_tlog(p)
    assert [round(s.t_s, 6) for s in log.samples] == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 0.9]
    assert [round(s.rel_alt_m, 3) for s in log.samples] == [30.0, 30.1, 30.2, 30.3, 30.4, 30.5, 30.6, 30.8, 30.9]
    [e] = log.discontinuities
    assert e["kind"] == "time_back" and e["t_s"] == pytest.approx(0.7) and e["to_t_s"] == pytest.approx(-0.8)


def test_tlog_concatenated_twice_is_a_time_restart(tmp_path):
    p = write_tlog(tmp_path / "f.tlog", flight())
    once = read_tlog(p)
    p2 = tmp_path / "twice.tlog"
    p2.write_bytes(p.read_bytes() * 2)
    r = run_cli("telemetry", "info", p2, "--json", timeout=60)
    info = json.loads(r.stdout)
    assert info["rate_hz"]["GLOBAL_POSITION_INT"] == pytest.approx(once.rate_hz["GLOBAL_POSITION_INT"]) == 10.0
    assert info["n_samples"] == 10 and info["duration_s"] == pytest.approx(0.9)
    [e] = info["discontinuities"]
    assert e["kind"] == "time_restart" and e["to_t_s"] == 0.0 and e["dropped"] == len(mv.frame_tlog(p.read_bytes()).records)
    assert "time restarts 0.900 -> 0.000 s" in r.stderr  # the warning


def test_replay_keeps_its_height_through_a_no_return(tmp_path):
    """A live replay where one DISTANCE_SENSOR packet reads its maximum: every frame keeps
    the barometric height (was 655 m from that packet on); --altitude-m replaces it and
    replay.json says so."""
    from rangebench.replay import ReplayConfig, replay
    from tests.helpers.replay import make_run

    samples = [s for s in flight(n=31, dt=1 / 30)]
    p = write_tlog(tmp_path / "f.tlog", samples)
    fr = mv.frame_tlog(p.read_bytes())
    enc = mv.new_encoder(1, 1)
    out = b""
    for r in fr.records:
        out += mv.tlog_record(r.t_us, bytes(r.msg.get_msgbuf()))
        if r.msg.get_type() == "GLOBAL_POSITION_INT" and r.t_us == T0_US + 500_000:
            m = enc.distance_sensor_encode(r.msg.time_boot_ms, 20, 65535, 65535, 0, 0, DOWN, 0)
            out += mv.tlog_record(r.t_us, m.pack(enc))
    p.write_bytes(out)
    run = make_run(tmp_path / "run", p, n_frames=12)
    res = replay(run, ReplayConfig(telemetry=str(p), speed=50, show_table=False), protocols.get)
    alts = [f["altitude_m"] for f in res["per_frame"]]
    assert alts == pytest.approx([30.0 + 0.1 * 30 * i / 12 for i in range(12)], abs=1e-5)  # the barometer's
    assert res["height"]["rangefinder"] == {"in_range": 0, "no_return": 1, "not_down": 0}
    given = replay(run, ReplayConfig(telemetry=str(p), speed=50, show_table=False, altitude_m=50.0), protocols.get)
    assert [f["altitude_m"] for f in given["per_frame"]] == [50.0] * 12
    assert given["user_given"] == {"altitude_m": 50.0} and "user-given" in given["height"]["rule"]
    saved = json.loads((run / "replay.json").read_text())
    assert saved["user_given"] == {"altitude_m": 50.0}
    asked = replay(run, ReplayConfig(telemetry=str(p), speed=50, show_table=False, height_source="rangefinder"), protocols.get)
    assert [f["altitude_m"] for f in asked["per_frame"]] == alts  # nothing in range: the barometer, said so
    assert asked["height"]["rule"].endswith("(no reading in range came: the barometric height was used)")
    ref = camera.GeoReference(47.0, 8.0)
    assert camera.pose_from_telemetry(samples[0], ref).position_m[2] == 30.0
