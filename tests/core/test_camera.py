import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rangebench import camera
from rangebench.types import CameraPose, TelemetrySample
from tests.helpers.cli import run_cli


def test_nadir_centre_ray_hits_ground_at_altitude():
    cam = camera.intrinsics(3840, 2160, hfov_deg=72)
    pose = camera.camera_pose([0, 0, 50], pitch_rad=-math.pi / 2)
    hit = camera.pixel_to_ground(cam, pose, [[1920, 1080]])
    assert hit.hit[0]
    assert hit.slant_range_m[0] == pytest.approx(50.0, abs=1e-9)
    assert hit.ground_range_m[0] == pytest.approx(0.0, abs=1e-9)


def test_pitch_minus_45_at_40m():
    cam = camera.intrinsics(3840, 2160, hfov_deg=72)
    pose = camera.camera_pose([0, 0, 40], pitch_rad=math.radians(-45))
    hit = camera.pixel_to_ground(cam, pose, [[1920, 1080]])
    assert hit.slant_range_m[0] == pytest.approx(56.5685, abs=1e-3)
    assert hit.ground_range_m[0] == pytest.approx(40.0, abs=1e-9)
    # heading north (yaw 0): the ground point is straight north
    assert hit.point_m[0][:2] == pytest.approx([0.0, 40.0], abs=1e-9)


def test_yaw_is_clockwise_from_north():
    pose = camera.camera_pose([0, 0, 10], pitch_rad=math.radians(-45), yaw_rad=math.radians(90))
    cam = camera.intrinsics(640, 480, hfov_deg=60)
    p = camera.pixel_to_ground(cam, pose, [[320, 240]]).point_m[0]
    assert p[:2] == pytest.approx([10.0, 0.0], abs=1e-9)  # yaw 90 = east


def test_image_right_is_east_when_looking_north():
    cam = camera.intrinsics(640, 480, hfov_deg=60)
    pose = camera.camera_pose([0, 0, 10], pitch_rad=math.radians(-30))
    right = camera.pixel_to_ground(cam, pose, [[600, 400]]).point_m[0]
    left = camera.pixel_to_ground(cam, pose, [[40, 400]]).point_m[0]
    assert right[0] > 0 > left[0]


def test_ray_above_horizon_misses():
    cam = camera.intrinsics(640, 480, hfov_deg=60)
    pose = camera.camera_pose([0, 0, 10], pitch_rad=math.radians(-5))
    hit = camera.pixel_to_ground(cam, pose, [[320, 0]])
    assert not hit.hit[0] and np.isnan(hit.slant_range_m[0])


def test_fov_conversions():
    cam = camera.intrinsics(3840, 2160, hfov_deg=72)
    assert cam.hfov_deg == pytest.approx(72)
    d = camera.dfov_from_hfov(72, 3840, 2160)
    assert d == pytest.approx(79.629, abs=1e-3)
    assert camera.hfov_from_dfov(d, 3840, 2160) == pytest.approx(72)
    cam2 = camera.intrinsics(3840, 2160, dfov_deg=d)
    assert cam2.fx == pytest.approx(cam.fx)
    # DJI Mini 3: 82.1 deg DFOV at 4000x2250 (16:9)
    assert camera.intrinsics(4000, 2250, dfov_deg=82.1).hfov_deg == pytest.approx(74.4, abs=0.1)
    with pytest.raises(ValueError):
        camera.intrinsics(100, 100)


def test_person_height():
    cam = camera.intrinsics(3840, 2160, hfov_deg=72)
    pose = camera.camera_pose([0, 0, 0.875], pitch_rad=0.0)  # level camera at half height
    h = camera.person_height_px(cam, pose, [[0, 20]], 1.75)[0]
    assert h == pytest.approx(cam.fy * 1.75 / 20, rel=1e-9)


poses = st.builds(
    lambda x, y, alt, roll, pitch, yaw: camera.camera_pose([x, y, alt], math.radians(roll), math.radians(pitch), math.radians(yaw)),
    st.floats(-100, 100), st.floats(-100, 100), st.floats(2, 150), st.floats(-20, 20), st.floats(-90, -10), st.floats(-180, 180))


@settings(max_examples=200, deadline=None)
@given(pose=poses, u=st.floats(0, 3839), v=st.floats(1300, 2159))
def test_pixel_ground_pixel_round_trip(pose, u, v):
    cam = camera.intrinsics(3840, 2160, hfov_deg=72)
    hit = camera.pixel_to_ground(cam, pose, [[u, v]])
    if not hit.hit[0]:
        return
    back = camera.project(cam, pose, hit.point_m)
    assert back.in_front[0]
    assert np.abs(back.uv_px[0] - [u, v]).max() < 1e-6
    assert hit.slant_range_m[0] == pytest.approx(np.linalg.norm(hit.point_m[0] - pose.position_m))


def test_round_trip_with_distortion():
    cam = camera.intrinsics(1920, 1080, hfov_deg=80, distortion=(-0.1, 0.02, 0.001, -0.001))
    pose = camera.camera_pose([3, 4, 30], pitch_rad=math.radians(-40), yaw_rad=0.3)
    uv = np.array([[100.0, 900.0], [960.0, 600.0], [1800.0, 1000.0]])
    hit = camera.pixel_to_ground(cam, pose, uv)
    back = camera.project(cam, pose, hit.point_m)
    assert np.abs(back.uv_px - uv).max() < 1e-4


def test_geodetic_round_trip_and_scale():
    ref = (47.3769, 8.5417)
    enu = camera.geodetic_to_enu(47.3769 + 0.001, 8.5417, 0.0, *ref)
    assert enu[1] == pytest.approx(111.2, abs=0.3)  # 0.001 deg latitude ~ 111 m north
    assert abs(enu[0]) < 1e-6
    back = camera.enu_to_geodetic(np.array([123.4, -56.7, 12.0]), *ref)
    assert camera.geodetic_to_enu(back[0], back[1], back[2], *ref) == pytest.approx([123.4, -56.7, 12.0], abs=1e-6)


def test_pose_from_telemetry_gimbal_earth_and_vehicle_frame():
    ref = camera.GeoReference(47.0, 8.0)
    R = camera.camera_R_from_angles(0.0, math.radians(-30), math.radians(40))
    q = camera.gimbal_quaternion_from_camera_R(R)
    s = TelemetrySample(t_s=0, lat_deg=47.0, lon_deg=8.0, rel_alt_m=20, yaw_rad=math.radians(10),
                        gimbal_q_wxyz=tuple(q), gimbal_yaw_in_earth_frame=True)
    pose = camera.pose_from_telemetry(s, ref)
    assert np.allclose(pose.R_world_from_cam, R, atol=1e-9)
    assert pose.position_m == pytest.approx([0, 0, 20], abs=1e-6)
    # same camera with yaw relative to a vehicle heading of 10 deg: gimbal yaw 30 deg
    q_rel = camera.gimbal_quaternion_from_camera_R(camera.camera_R_from_angles(0.0, math.radians(-30), math.radians(30)))
    s2 = TelemetrySample(t_s=0, lat_deg=47.0, lon_deg=8.0, rel_alt_m=20, yaw_rad=math.radians(10),
                         gimbal_q_wxyz=tuple(q_rel), gimbal_yaw_in_earth_frame=False)
    assert np.allclose(camera.pose_from_telemetry(s2, ref).R_world_from_cam, R, atol=1e-9)
    # no gimbal: fixed nadir camera under a level vehicle
    s3 = TelemetrySample(t_s=0, lat_deg=47.0, lon_deg=8.0, rel_alt_m=50)
    p3 = camera.pose_from_telemetry(s3, ref)
    assert p3.R_world_from_cam[:, 2] == pytest.approx([0, 0, -1], abs=1e-9)


def test_euler_quaternion_helpers():
    R = camera.euler_to_R(0.1, -0.4, 2.0)
    assert camera.R_to_euler(R) == pytest.approx((0.1, -0.4, 2.0))
    assert np.allclose(camera.quat_to_R(camera.R_to_quat(R)), R)
    q = camera.quat_slerp(camera.R_to_quat(camera.rot_z(0.0)), camera.R_to_quat(camera.rot_z(1.0)), 0.25)
    assert np.allclose(camera.quat_to_R(q), camera.rot_z(0.25))


def test_pose_validation_message():
    with pytest.raises(ValueError, match=r"position_m must be \(3\), got \(2,\)"):
        CameraPose(np.eye(3), np.zeros(2))


def test_geometry_cli_pixel_json():
    r = run_cli("geometry", "--size", "3840x2160", "--hfov", "72", "--alt", "40", "--pitch", "-45",
                "--pixel", "1920,1080", "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["slant_range_m"] == pytest.approx(56.5685, abs=1e-3)
    assert d["ground_range_m"] == pytest.approx(40.0, abs=1e-6)
    assert d["ground_xy_m"] == pytest.approx([0.0, 40.0], abs=1e-6)
    assert d["person_height_px"] > 0


def test_geometry_cli_footprint_json():
    r = run_cli("geometry", "--hfov", "72", "--alt", "40", "--pitch", "-45", "--json")
    d = json.loads(r.stdout)
    assert d["footprint"]["centre"]["ground_range_m"] == pytest.approx(40.0, abs=1e-6)
    # top edge: 45 + 22.2 deg below horizontal... still hits the ground
    assert d["footprint"]["top"]["ground_range_m"] > d["footprint"]["centre"]["ground_range_m"] > d["footprint"]["bottom"]["ground_range_m"]
    rows = {row["slant_range_m"]: row for row in d["person_height_table"]}
    assert rows[10.0]["ground_range_m"] is None  # closer than the altitude
    assert rows[50.0]["ground_range_m"] == pytest.approx(math.sqrt(50**2 - 40**2), abs=1e-6)


def test_geometry_cli_bad_input_is_one_line():
    r = run_cli("geometry", "--hfov", "72", "--alt", "40", "--size", "big")
    assert r.returncode == 1
    assert r.stderr.strip().count("\n") == 0 and "--size" in r.stderr
    r = run_cli("geometry", "--alt", "40")
    assert r.returncode == 1 and "--hfov" in r.stderr


def test_unbuilt_commands_exit_2_or_help_lists_all():
    r = run_cli("--help")
    for c in ("place", "eval", "view", "replay", "scenes", "avatars", "intent", "telemetry", "geometry"):
        assert c in r.stdout
