"""DJI subtitle dialects as DJI firmware writes them (fixtures modelled on the published
formats, values of our own): height reference, gimbal angles, GPS order, no-fix and
damaged records, truncated files, discontinuities, date-time-only files and the
user-given height / pitch."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rangebench import camera, protocols
from rangebench.errors import RangebenchError
from rangebench.telemetry import load_telemetry, parse_srt
from tests.helpers.cli import run_cli

REF = camera.GeoReference(0.0, 0.0, 0.0)


def _srt(bodies: list[str], dt_s: float = 1 / 30, t0_s: float = 0.0, font: bool = False) -> str:
    """Subtitles with time lines ``t0 + k dt`` around each body."""
    def tc(t):
        ms = int(round(t * 1000))
        return f"{ms // 3_600_000:02d}:{ms // 60_000 % 60:02d}:{ms // 1000 % 60:02d},{ms % 1000:03d}"
    out = []
    for k, b in enumerate(bodies):
        t = t0_s + k * dt_s
        out.append(f"{k + 1}\n{tc(t)} --> {tc(t + dt_s)}\n{b}\n")
    return "\n".join(out)


def _camera_angles(s):
    """(heading deg clockwise from north, pitch deg) of the camera's optical axis."""
    fwd = camera.pose_from_telemetry(s, REF).R_world_from_cam[:, 2]
    return math.degrees(math.atan2(fwd[0], fwd[1])), math.degrees(math.asin(fwd[2]))


# --- Mavic 3 / Mini 3: [rel_alt: .. abs_alt: ..], FrameCnt, date-time line
MAVIC3 = ('<font size="28">FrameCnt: {k}, DiffTime: 33ms\n2024-05-11 09:14:{s:02d}.{ms:03d}\n'
          '[iso: 100] [shutter: 1/1000.0] [fnum: 1.7] [ev: 0] [color_md : default] [focal_len: 24.00] '
          '[latitude: 46.20{k:04d}] [longitude: 6.14{k:04d}] [rel_alt: {rel:.3f} abs_alt: {abs_:.3f}] [ct: 5400] </font>')


def test_mavic3_relative_height_wins_over_absolute():
    text = _srt([MAVIC3.format(k=k, s=10, ms=33 * k, rel=1.3 + k, abs_=213.9 + k) for k in range(1, 4)])
    log = parse_srt(text, "DJI_0001.SRT")
    assert [s.rel_alt_m for s in log.samples] == [2.3, 3.3, 4.3]
    assert log.samples[0].lat_deg == 46.200001 and log.samples[2].lon_deg == 6.140003
    assert log.frame_numbers == [1, 2, 3] and log.height["kind"] == "relative" and log.height["fields"] == ["rel_alt"]
    assert log.summary()["srt"]["time_from"] == "time lines"


# --- Mavic 2 Pro / Zoom: spaced keys, longtitude, [altitude: ..] above sea level, BOM, CRLF
M2ZOOM = ('<font size="36">FrameCnt : {k}, DiffTime : 16ms\n2020-04-02 15:19:58,{ms:03d},764\n'
          '[iso : 120] [shutter : 1/2500.0] [fnum : 280] [ev : 0] [ct : 5003] [color_md : default] [focal_len : 240] '
          '[latitude : 31.45{k:04d}] [longtitude : 74.39{k:04d}] [altitude: {alt:.6f}] </font>')


def test_mavic2_absolute_altitude_is_taken_relative_to_the_first_or_the_given_ground(tmp_path):
    text = _srt([M2ZOOM.format(k=k, ms=16 * k, alt=213.983 + 0.5 * k) for k in range(3)], dt_s=1 / 60)
    p = tmp_path / "m2z.SRT"
    p.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    log = load_telemetry(p)
    assert [round(s.rel_alt_m, 6) for s in log.samples] == [0.0, 0.5, 1.0]  # not 214 m above the ground
    assert log.samples[1].lat_deg == 31.450001 and log.samples[1].lon_deg == 74.390001
    assert log.height["kind"] == "absolute" and log.height["ground_alt_m"] == pytest.approx(213.983)
    assert "first subtitle's altitude" in log.height["note"]
    given = load_telemetry(p, ground_alt_m=210.0)
    assert [round(s.rel_alt_m, 3) for s in given.samples] == [3.983, 4.483, 4.983]
    assert given.user_given == {"ground_alt_m": 210.0} and "user-given" in given.height["note"]
    r = run_cli("telemetry", "info", p, "--ground-alt-m", "210", "--json", timeout=60)
    info = json.loads(r.stdout)
    assert info["rel_alt_m"] == [pytest.approx(3.983), pytest.approx(4.983)]
    assert info["height"]["ground_from"] == "ground_alt_m (user-given)"
    assert "altitude is above sea level" in " ".join(run_cli("telemetry", "info", p, timeout=60).stdout.split())


def test_air2_srtcnt_frame_numbers():
    body = ('<font size="36">SrtCnt : {k}, DiffTime : 33ms\n2022-05-01 15:01:58,{ms:03d},716\n[iso : 100] '
            '[latitude: 41.42{k:04d}] [longitude: 2.16{k:04d}] [altitude: {alt:.6f}] </font>')
    log = parse_srt(_srt([body.format(k=k, ms=33 * k, alt=27.3 + k) for k in (5, 6)]), "air2.SRT")
    assert log.frame_numbers == [5, 6] and [s.rel_alt_m for s in log.samples] == [0.0, 1.0]


# --- Matrice 300: GPS(lat,lon,altM) BAROMETER:..M, one per second
def test_matrice300_latitude_first_with_units():
    bodies = [f"2022.06.21 16:06:{17 + k:02d}\nGPS(36.61{46 + k},-6.1120,0.0M) BAROMETER:{0.3 + 4 * k:.1f}M"
              for k in range(3)]
    log = parse_srt(_srt(bodies, dt_s=1.0), "m300.SRT")
    assert [(s.lat_deg, s.lon_deg) for s in log.samples] == [(36.6146, -6.112), (36.6147, -6.112), (36.6148, -6.112)]
    assert [s.rel_alt_m for s in log.samples] == [0.3, 4.3, 8.3] and log.height["fields"] == ["barometer"]
    assert log.srt["gps_order"].startswith("latitude first: GPS(lat, lon, altitude with a unit)")


# --- Phantom 3 / Mavic Pro: HOME(lon,lat) date + GPS(lon,lat,sats) BAROMETER or Hb/Hs
def test_old_phantom_hb_and_lon_first_by_range():
    bodies = [f"HOME(149.0251,-20.2532) 2017.8.5 14:11:{51 + k}\nGPS(149.0251,-20.253{3 + k},16) "
              f"Hb:{1.9 + k:.1f} Hs:0.4\nISO:100 TV:60 EV: 0 IR:F2.8" for k in range(3)]
    log = parse_srt(_srt(bodies, dt_s=1.0, t0_s=1.0), "old.SRT")
    assert [(s.lat_deg, s.lon_deg, s.rel_alt_m) for s in log.samples] == [
        (-20.2533, 149.0251, 1.9), (-20.2534, 149.0251, 2.9), (-20.2535, 149.0251, 3.9)]
    assert log.srt["gps_order"] == "longitude first: GPS of subtitle 1 starts with 149.025"


def test_mavic_pro_no_fix_record_is_skipped_and_counted(tmp_path):
    bodies = [f"HOME(-1.2218,42.4668) 2018.08.19 08:00:{36 + k}\nGPS({g}) BAROMETER:{k:.1f}\n"
              f"ISO:100 Shutter:60 EV: Fnum:2.2 " for k, g in enumerate(["-1.2218,42.4668,11", "N/A,N/A,3",
                                                                           "-1.2219,42.4669,11"])]
    p = tmp_path / "mp.SRT"
    p.write_text(_srt(bodies, dt_s=1.0))
    log = load_telemetry(p)
    assert [(s.t_s, s.lat_deg, s.lon_deg) for s in log.samples] == [(0.0, 42.4668, -1.2218), (2.0, 42.4669, -1.2219)]
    assert log.bad_values["count"] == 1 and log.srt["skipped"] == {"no_fix": 1, "damaged": 0, "impossible": 0}
    assert log.bad_values["first"][0] == {"message": "subtitle 2", "field": "GPS", "value": "N/A", "t_s": 1.0}
    assert log.srt["gps_order"].startswith("longitude first: DJI's GPS(lon, lat, ..) order")
    r = run_cli("telemetry", "info", p, timeout=60)
    out = " ".join(r.stdout.split())
    assert r.returncode == 0 and "1 without a GPS fix (N/A)" in out and "subtitle 2.GPS = N/A" in out


def test_zero_zero_before_the_fix_is_no_fix():
    text = _srt([MAVIC3.format(k=1, s=1, ms=0, rel=0.0, abs_=200.0).replace("46.200001", "0.000000")
                 .replace("6.140001", "0.000000"), MAVIC3.format(k=2, s=1, ms=33, rel=0.1, abs_=200.1)])
    log = parse_srt(text, "a.SRT")
    assert len(log.samples) == 1 and log.srt["skipped"]["no_fix"] == 1


# --- Phantom 4 RTK / Pro: comma list with GPS (lon, lat, sats), H, F.PRY, G.PRY
P4RTK = ("F/5.6, SS 400, ISO 100, EV 0, GPS (-58.8517{k}, -34.2379{k}, 15), HOME (-58.847509, -34.232707, -57.98m), "
         "D 698.70m, H {h:.2f}m, H.S 0.00m/s, V.S 0.00m/s, F.PRY (2.7°, -7.0°, 110.1°), G.PRY ({gp:.1f}°, 0.0°, 110.4°)")


def test_p4rtk_gimbal_angles_point_the_camera():
    log = parse_srt(_srt([P4RTK.format(k=k, h=85.8 + k, gp=-24.4 - k) for k in range(2)], dt_s=1.0), "p4.SRT")
    s = log.samples[1]
    assert (s.lat_deg, s.lon_deg, s.rel_alt_m) == (-34.23791, -58.85171, 86.8)
    assert math.degrees(s.pitch_rad) == pytest.approx(2.7) and math.degrees(s.roll_rad) == pytest.approx(-7.0)
    assert math.degrees(s.yaw_rad) == pytest.approx(110.1)
    heading, pitch = _camera_angles(s)
    assert heading == pytest.approx(110.4, abs=1e-6) and pitch == pytest.approx(-25.4, abs=1e-6)
    assert log.summary()["has_gimbal"] is True
    assert camera.pose_from_telemetry(s, camera.GeoReference(-34.23791, -58.85171, 0.0)).position_m[2] == 86.8


def test_mavic_mini_height_with_na_speeds():
    text = _srt(["F/2.8, SS 30.15, ISO 260, EV -1.7, GPS (-121.7458, 48.0771, 17), D 221.21m, H 200.70m, "
                 "H.S n/a, V.S n/a "], dt_s=1.0)
    s = parse_srt(text, "mini.SRT").samples[0]
    assert (s.lat_deg, s.lon_deg, s.rel_alt_m, s.gimbal_q_wxyz) == (48.0771, -121.7458, 200.7, None)


def test_gb_pitch_without_yaw_follows_the_heading():
    text = _srt(["[latitude: 46.2] [longitude: 6.1] [rel_alt: 30.0 abs_alt: 400.0] [gb_pitch: -60.0] "
                 "[drone_yaw: 45.0]"])
    s = parse_srt(text, "g.SRT").samples[0]
    heading, pitch = _camera_angles(s)
    assert heading == pytest.approx(45.0, abs=1e-6) and pitch == pytest.approx(-60.0, abs=1e-6)


# --- date-time lines only (no time lines), no height: refused unless the height is given
MAVIC2_STYLE = "\n\n".join(f"{k + 1}\n2017.08.05 14:11:{51 + k},393,525\n[latitude : -20.253{k}] "
                           f"[longtitude : 149.0251] [iso : 100] [shutter : 1/60.0] [ev : 0] [fnum : 220]"
                           for k in range(3)) + "\n"


def test_date_time_only_file_without_height(tmp_path):
    p = tmp_path / "m2.SRT"
    p.write_text(MAVIC2_STYLE)
    r = run_cli("telemetry", "info", p, "--json", timeout=60)
    assert r.returncode == 1 and r.stdout == "" and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [
        f"error: {p}: subtitle 1: no height (expected 'rel_alt: ..', 'altitude: ..', 'BAROMETER: ..', 'Hb: ..' or "
        f"'H ..m'; no subtitle of the file has one): give the height flown as altitude_m (--altitude-m)"]
    r = run_cli("telemetry", "info", p, "--altitude-m", "50", "--pitch-deg", "-30", "--json", timeout=60)
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["user_given"] == {"altitude_m": 50.0, "pitch_deg": -30.0} and info["rel_alt_m"] == [50.0, 50.0]
    assert info["height"]["kind"] == "user-given" and info["srt"]["time_from"] == "date-time lines"
    assert info["srt"]["first_date_time"] == "2017-08-05 14:11:51.393000"
    log = load_telemetry(p, altitude_m=50.0, pitch_deg=-30.0)
    assert [s.t_s for s in log.samples] == [0.0, 1.0, 2.0]
    assert _camera_angles(log.samples[0])[1] == pytest.approx(-30.0, abs=1e-6)
    text = run_cli("telemetry", "info", p, "--altitude-m", "50", timeout=60).stdout
    assert "altitude_m = 50 user-given" in text


def test_bad_user_values_are_one_line(tmp_path):
    p = tmp_path / "m2.SRT"
    p.write_text(MAVIC2_STYLE)
    for flag, v, msg in (("--altitude-m", "nan", "--altitude-m: expected the height flown above the ground"),
                         ("--pitch-deg", "120", "--pitch-deg: expected a camera pitch in [-90, 90] degrees")):
        r = run_cli("telemetry", "info", p, flag, v, timeout=60)
        assert r.returncode == 1 and r.stderr.strip().splitlines()[-1].startswith(f"error: {msg}"), r.stderr


# --- damaged and truncated
def test_damaged_record_in_the_middle_and_cut_end_keep_the_good_records():
    good = [MAVIC3.format(k=k, s=10, ms=33 * k, rel=40.0 + 0.1 * k, abs_=400.0) for k in range(1, 6)]
    good[1] = good[1].replace("[latitude: 46.200002]", "[latitude: 46.2x0002]")  # damaged value
    good[2] = good[2].replace(" [longitude: 6.140003]", "")  # a field lost
    text = _srt(good)
    cut = text[:text.rindex("[rel_alt")] + "[rel_alt: 4"  # the file ends inside the last subtitle
    log = parse_srt(cut, "cut.SRT")
    assert log.frame_numbers == [1, 4] and [s.rel_alt_m for s in log.samples] == [40.1, 40.4]
    assert log.srt["skipped"] == {"no_fix": 0, "damaged": 3, "impossible": 0}
    assert [(b["message"], b["field"], b["value"]) for b in log.bad_values["first"]] == [
        ("subtitle 2", "latitude", "damaged"), ("subtitle 3", "longitude", "missing"),
        ("subtitle 5", "end of file", "cut short")]


# --- discontinuities
def test_two_recordings_in_one_file_are_reported():
    first = [P4RTK.format(k=k, h=17.39 - 0.01 * k, gp=-45.4) for k in range(3)]
    second = [M2ZOOM.format(k=k, ms=0, alt=120.061 + 0.01 * k).replace("31.450", "-34.2379").replace("74.390", "-58.8517")
              for k in range(3)]  # the same place, another drone's format
    text = _srt(first + second, dt_s=0.033, t0_s=904.904)
    log = parse_srt(text, "mix.SRT")
    d = log.discontinuities
    assert [e["kind"] for e in d] == ["height_source_change"]
    assert d[0]["subtitle"] == 4 and d[0]["from"] == "h" and d[0]["to"] == "altitude"
    assert d[0]["t_s"] == pytest.approx(904.904 + 3 * 0.033)
    assert log.height["kind"] == "mixed"
    jump = parse_srt(_srt([MAVIC3.format(k=1, s=1, ms=0, rel=17.39, abs_=0.0),
                           MAVIC3.format(k=2, s=1, ms=33, rel=120.06, abs_=0.0)]), "j.SRT").discontinuities
    assert jump == [{"kind": "height_jump", "t_s": 0.033, "from_t_s": 0.0, "from_m": 17.39, "to_m": 120.06,
                     "subtitle": 2}]


def test_time_going_back_is_reported_not_resorted(tmp_path):
    bodies = [MAVIC3.format(k=k, s=1, ms=0, rel=10.0 + k, abs_=0.0) for k in range(1, 7)]
    text = _srt(bodies[:3]) + "\n" + _srt(bodies[3:])  # a second recording appended: time restarts at 0
    log = parse_srt(text, "two.SRT")
    assert [s.rel_alt_m for s in log.samples] == [11.0, 12.0, 13.0]
    assert log.discontinuities == [{"kind": "time_restart", "t_s": 0.067, "to_t_s": 0.0,
                                    "dropped": 3, "subtitle": 4}]
    blip = _srt(bodies).replace("00:00:00,100 --> 00:00:00,133", "00:00:00,010 --> 00:00:00,133")
    log = parse_srt(blip, "blip.SRT")
    assert log.frame_numbers == [1, 2, 3, 5, 6]
    assert [e["kind"] for e in log.discontinuities] == ["time_back"] and log.discontinuities[0]["subtitle"] == 4
    p = tmp_path / "two.SRT"
    p.write_text(text)
    out = " ".join(run_cli("telemetry", "info", p, timeout=60).stdout.split())
    assert "time restarts 0.067 -> 0.000 s (subtitle 4): a second log appended? its 3 record(s) not used" in out


def test_whole_file_refusals_are_one_line():
    with pytest.raises(RangebenchError, match=r"x\.SRT: subtitle 1 \(t=0\.000 s\): no latitude/longitude"):
        parse_srt(_srt(["[rel_alt: 3.0]", "[rel_alt: 3.1]"]), "x.SRT")
    with pytest.raises(RangebenchError, match=r"x\.SRT: no usable subtitles: all 2 were skipped \(2 without a GPS "
                                              r"fix; first: subtitle 1\.GPS = N/A at t=0\.000 s\)"):
        parse_srt(_srt(["GPS(N/A,N/A,0) BAROMETER:1.0"] * 2), "x.SRT")
    log = parse_srt(_srt(["[latitude: 46.2] [longitude: 6.1]"] * 2), "x.SRT", altitude_m=12.0)
    assert np.allclose([s.rel_alt_m for s in log.samples], 12.0)


def test_user_scene_yaml_gives_the_height_and_says_so(tmp_path):
    """``telemetry: {file: .., altitude_m: 50, pitch_deg: -40}`` in a user scene: the
    poses fly at 50 m with the camera 40 degrees down, and the scene says both are
    user-given; the plain path form still reads the file's own height."""
    import cv2

    from rangebench.scenes import open_scene
    from rangebench.video import VideoWriter

    with VideoWriter(tmp_path / "clip.mp4", 30, 64, 36) as w:
        for _ in range(3):
            w.write(np.full((36, 64, 3), 90, np.uint8))
    cv2.imwrite(str(tmp_path / "mask.png"), np.ones((36, 64), np.uint8))
    (tmp_path / "m2.SRT").write_text(_srt([f"[latitude : 46.2000{k}] [longtitude : 6.1400{k}] [iso : 100]"
                                           for k in range(4)]))
    (tmp_path / "z.SRT").write_text(_srt([M2ZOOM.format(k=k, ms=0, alt=213.98 + k) for k in range(4)]))

    def scene(telemetry: str):
        y = tmp_path / "mine.yaml"
        y.write_text(f"name: mine\nkind: user\ncamera: {{dfov_deg: 82.0}}\nsequence_length: 3\n"
                     f"allowed_classes: [paved]\nuser:\n  clip: clip.mp4\n  telemetry: {telemetry}\n"
                     f"  ground: {{mask_image: mask.png, classes: {{0: other, 1: paved}}}}\n")
        return open_scene(y)

    u = scene("{file: m2.SRT, altitude_m: 50, pitch_deg: -40}")
    assert [p.position_m[2] for p in u.poses] == [50.0, 50.0, 50.0]
    assert math.degrees(math.asin(u.poses[0].R_world_from_cam[2, 2])) == pytest.approx(-40.0, abs=1e-6)
    t = u.info()["telemetry"]
    assert t["user_given"] == {"altitude_m": 50.0, "pitch_deg": -40.0} and t["height"]["kind"] == "user-given"
    z = scene("z.SRT").info()
    assert z["altitude_m"] == [0.0, pytest.approx(2.0, abs=0.02)]  # 213.98 m above sea level is the ground
    assert z["telemetry"]["height"]["kind"] == "absolute" and z["telemetry"]["user_given"] == {}
    with pytest.raises(RangebenchError, match=r"m2\.SRT: subtitle 1 \(t=0\.000 s\): no height"):
        scene("m2.SRT")
    with pytest.raises(RangebenchError, match=r"mine\.yaml: user\.telemetry\.altitude_m: expected input should be "
                                              r"greater than 0, got -5$"):
        scene("{file: m2.SRT, altitude_m: -5}")


def test_gps_order_is_decided_per_style_in_a_mixed_file():
    """A Matrice subtitle (latitude first, height with a unit) after Phantom ones
    (longitude first, decided by a longitude of 149): each keeps its own order."""
    text = _srt(["HOME(149.0251,-20.2532) 2017.8.5 14:11:51\nGPS(149.0251,-20.2533,16) BAROMETER:1.9",
                 "GPS(-20.2534,149.0252,0.0M) BAROMETER:2.0M"], dt_s=1.0)
    log = parse_srt(text, "mix.SRT")
    assert [(s.lat_deg, s.lon_deg) for s in log.samples] == [(-20.2533, 149.0251), (-20.2534, 149.0252)]
    assert log.srt["gps_order"] == ("longitude first: GPS of subtitle 1 starts with 149.025; latitude first: GPS "
                                    "of subtitle 2 ends with 149.025")


def test_place_on_a_user_scene_records_the_user_given_telemetry(tmp_path):
    """A run placed on footage whose SRT has no height: its manifest says the 12 m and the
    -30 deg pitch were user-given, and its camera poses fly at 12 m."""
    import cv2

    from rangebench.place import PlaceConfig
    from rangebench.place.run import run_place
    from rangebench.video import VideoWriter

    with VideoWriter(tmp_path / "clip.mp4", 30, 320, 180) as w:
        for _ in range(6):
            w.write(np.full((180, 320, 3), 120, np.uint8))
    cv2.imwrite(str(tmp_path / "mask.png"), np.ones((180, 320), np.uint8))
    (tmp_path / "m2.SRT").write_text(_srt([f"[latitude : 46.2000{k}] [longtitude : 6.1400{k}] [iso : 100]"
                                           for k in range(8)]))
    (tmp_path / "mine.yaml").write_text(
        "name: mine\nkind: user\ncamera: {dfov_deg: 82.0}\nsequence_length: 6\nallowed_classes: [paved]\nuser:\n"
        "  clip: clip.mp4\n  telemetry: {file: m2.SRT, altitude_m: 12, pitch_deg: -30}\n"
        "  ground: {mask_image: mask.png, classes: {0: other, 1: paved}}\n")
    run_place(PlaceConfig(scene=str(tmp_path / "mine.yaml"), characters=2, cutouts=0, body="mannequin"),
              tmp_path / "run", show_progress=False, protocol=protocols.for_scene)
    man = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert man["format_version"] == 1
    assert man["telemetry"]["user_given"] == {"altitude_m": 12.0, "pitch_deg": -30.0}
    assert man["telemetry"]["height"]["kind"] == "user-given" and man["telemetry"]["file"].endswith("m2.SRT")
    poses = np.load(tmp_path / "run" / "poses.npz")
    assert np.allclose(poses["position_m"][:, 2], 12.0)
