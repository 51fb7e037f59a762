"""`rangebench eval --tiling adaptive` end to end on the tiny real run folder: layouts
from the run's poses recorded in the manifest and the detections' provenance, and the
uniform fallback (one warning) for a run without poses."""

import json
import shutil

import pytest

from tests.helpers.cli import run_cli
from tests.helpers.evalscene import build_run

BINS = "0,5,10,20,30,inf"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("evaladaptive") / "runs"
    build_run(root / "posed", n_frames=4)
    shutil.copytree(root / "posed", root / "poseless")
    (root / "poseless" / "poses.npz").unlink()
    return root


def test_eval_adaptive_uses_the_pose_and_says_so(runs):
    run = runs / "posed"
    r = run_cli("eval", "--run", run, "--bins", BINS, "--tiling", "adaptive", "--adaptive-goal", "speed",
                "--no-rerun", "--json", timeout=900)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    t = res["tiling"]
    assert t["mode"] == "adaptive" and t["config"]["goal"] == "speed"
    assert t["frames_adaptive"] == 4 and t["frames_uniform_fallback"] == 0
    bands, skipped = t["first_layout"]["bands"], t["first_layout"]["skipped_rows"]
    assert bands and all(b["scale"] <= 1 for b in bands)
    # the 27 px person at 25 m is beyond what a 1x tile can lift: its rows are named, not swept
    assert any(s["reason"].startswith("unreachable") for s in skipped)
    man = json.loads((run / "eval_manifest.json").read_text())
    assert man["options"]["tiling"]["mode"] == "adaptive"
    assert man["detections_cache"]["key"]["tiling"]["adaptive"]["goal"] == "speed"
    near = next(e for e in res["bins"] if e["bin"] == "5-10" and e["series"] == "avatar")
    assert near["detection_rate"] == 1.0  # the 120 px person is still found in every frame
    dets = json.loads((run / "detections.json").read_text())
    assert dets and all(":b" in d["provenance"] or d["provenance"] == "full" for d in dets)


def test_eval_adaptive_without_poses_falls_back_with_one_warning(runs):
    run = runs / "poseless"
    r = run_cli("eval", "--run", run, "--bins", BINS, "--tiling", "adaptive", "--no-rerun", "--json", timeout=900)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("has no camera pose") == 1, r.stderr
    t = json.loads(r.stdout)["tiling"]
    assert t["frames_uniform_fallback"] == 4 and t["frames_adaptive"] == 0
    dets = json.loads((run / "detections.json").read_text())
    assert dets and all(":b" not in d["provenance"] for d in dets)  # the uniform grid's labels


def test_tiling_options_are_checked(runs):
    r = run_cli("eval", "--run", runs / "posed", "--tiling", "diagonal")
    assert r.returncode == 1 and r.stderr.strip().splitlines()[-1].startswith("error: --tiling")
    r = run_cli("eval", "--run", runs / "posed", "--max-range-m", "80")
    assert r.returncode == 1 and "--max-range-m applies to --tiling adaptive" in r.stderr


def test_replay_adaptive_lays_tiles_out_from_the_live_pose(tmp_path):
    """replay --tiling adaptive sweeps every placed frame itself, with the layout of the
    pose just received (4 m up, 20 deg down, over a grey clip: no one found, every frame
    laid out, the sky above the horizon named as not swept)."""
    import math

    from rangebench import camera as geo
    from rangebench.telemetry import quantize_sample, write_tlog
    from rangebench.types import TelemetrySample
    from rangebench.viz.recording import read_entities
    from tests.helpers.replay import REF, make_run

    R = geo.camera_R_from_angles(0.0, math.radians(-20.0), 0.0)
    q = tuple(geo.gimbal_quaternion_from_camera_R(R))
    samples = [quantize_sample(TelemetrySample(t_s=i / 30, lat_deg=REF.lat_deg, lon_deg=REF.lon_deg, rel_alt_m=4.0,
                                               yaw_rad=0.0, gimbal_q_wxyz=q)) for i in range(31)]
    tlog = write_tlog(tmp_path / "flight.tlog", samples)
    run = make_run(tmp_path / "run", tlog, n_frames=4)
    rrd = tmp_path / "replay.rrd"
    r = run_cli("replay", "--run", run, "--telemetry", tlog, "--speed", "20", "--tiling", "adaptive",
                "--adaptive-goal", "range", "--rerun", "save", rrd, "--json", timeout=900)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["frames"]["placed"] == 4
    t = res["tiling"]
    assert t["mode"] == "adaptive" and t["config"]["goal"] == "range" and t["mean_tiles_per_frame"] > 0
    assert all(f["detections_m"] == [] for f in res["per_frame"])  # the clip is plain grey
    assert all(f["altitude_m"] == pytest.approx(4.0, abs=0.01) for f in res["per_frame"])
    ents = {k.lstrip("/"): v for k, v in read_entities(rrd).items()}
    assert ents["world/camera/image/tiles"]["rows"] == 4
    assert ents["world/camera/image/tiles/not_swept"]["rows"] == 4


def test_eval_adaptive_on_worker_processes_matches_serial(runs):
    """Workers lay out their own frames from the run's poses: the same detections, byte for byte."""
    out = {}
    for name, extra in (("serial", []), ("w2", ["--workers", "2"])):
        run = runs / f"range_{name}"
        shutil.copytree(runs / "posed", run, ignore=shutil.ignore_patterns("detections.json", "eval_manifest.json",
                                                                            "metrics.*", "figure.png", "tracks.json"))
        r = run_cli("eval", "--run", run, "--bins", BINS, "--tiling", "adaptive", "--adaptive-goal", "range",
                    "--no-rerun", "--no-intent", "--json", *extra, timeout=900)
        assert r.returncode == 0, r.stderr
        out[name] = json.loads(r.stdout)
        out[name + "_dets"] = (run / "detections.json").read_bytes()
    assert out["serial_dets"] == out["w2_dets"] and json.loads(out["w2_dets"])
    assert all(":b" in d["provenance"] or d["provenance"] == "full" for d in json.loads(out["w2_dets"]))
    t = out["w2"]["tiling"]
    assert t["frames_adaptive"] == 4 and t["config"]["goal"] == "range"
