"""`rangebench replay` against live MAVLink on loopback: our sender, pymavlink's
mavplayback.py, and injected faults. Every socket binds 127.0.0.1; every loop is bounded."""

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from rangebench import camera, protocols
from rangebench.errors import RangebenchError
from rangebench.replay import ReplayConfig, detection_distances, replay
from rangebench.telemetry import poses_for_frames, read_tlog, write_tlog
from rangebench.telemetry.live import (
    LOST,
    RECEIVING,
    STALE,
    WAITING,
    FaultPlan,
    LinkState,
    LinkStats,
    SeqTracker,
    normalize_device,
    send_tlog,
)
from tests.helpers.cli import ROOT, run_cli
from tests.helpers.replay import FPS, REF, H, W, flight, free_port, make_run, wait_bound


def offline_track_distances(run: Path, tlog: Path, n_frames: int) -> list[dict]:
    """Per frame {track_id: distance} from the tlog read offline (the reference)."""
    from rangebench.detect import from_coco_results

    cam = camera.intrinsics(W, H, hfov_deg=72)
    poses = poses_for_frames(read_tlog(tlog), n_frames, FPS, REF)
    dets = from_coco_results(json.loads((run / "detections.json").read_text()))
    out = []
    for i, p in enumerate(poses):
        d = dets[i]
        dist = detection_distances(cam, p, d)
        out.append({str(int(t)): float(v) for t, v in zip(d.track_id, dist)})
    return out


@pytest.fixture(scope="module")
def flight_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    tlog = write_tlog(d / "flight.tlog", flight(3.0))
    run = make_run(d / "run", tlog, n_frames=37)  # frames 0-3.0 s: the last one needs the last sample
    return d, tlog, run


def _in_thread(fn, *a, **kw):
    box = {}

    def target():
        try:
            box["result"] = fn(*a, **kw)
        except BaseException as e:  # re-raised in the test thread
            box["error"] = e

    th = threading.Thread(target=target, daemon=True)
    th.start()
    return th, box


# ----------------------------------------------------------------------------- unit parts

def test_seq_tracker_counts_gaps_duplicates_and_late_packets():
    class M:
        def __init__(self, seq, comp=1):
            self.seq, self.comp = seq, comp

        def get_srcSystem(self):
            return 1

        def get_srcComponent(self):
            return self.comp

        def get_seq(self):
            return self.seq

    st = LinkStats()
    tr = SeqTracker(st)
    accepted = [tr.accept(M(s)) for s in (250, 251, 251, 254, 253, 255, 0, 3)] + [tr.accept(M(7, comp=154))]
    assert accepted == [True, True, False, True, True, True, True, True, True]
    # lost: 252, 253 (then 253 came late), 1, 2 -> 3 still missing; one late; one duplicate
    assert (st.lost, st.reordered, st.duplicates) == (3, 1, 1)
    assert st.dropped()["lost_by_component"] == {"1/1": 3}


def test_seq_tracker_long_gap_wraps_estimated_from_rate():
    class M:
        def __init__(self, seq):
            self.seq = seq

        def get_srcSystem(self):
            return 1

        def get_srcComponent(self):
            return 1

        def get_seq(self):
            return self.seq % 256

    st = LinkStats()
    tr = SeqTracker(st)
    for k in range(10):  # 10 packets per second
        assert tr.accept(M(k), k * 0.1)
    assert tr.accept(M(310), 31.0)  # 300 packets lost: seq moved 45, wrapped once
    assert (st.lost, st.reordered) == (300, 0)
    assert tr.accept(M(305), 30.5) and st.reordered == 1  # a late one of them


def test_link_state_timeline():
    ls = LinkState(100.0)
    assert ls.update(100.5, False) == WAITING
    assert ls.update(101.0, True) == RECEIVING
    assert ls.update(102.9, False) == RECEIVING
    assert ls.update(103.0, False) == STALE
    assert ls.update(111.0, False) == LOST
    assert ls.update(111.5, True) == RECEIVING
    assert [(c["from"], c["to"], c["wall_s"]) for c in ls.changes] == [
        (WAITING, RECEIVING, 1.0), (RECEIVING, STALE, 3.0), (STALE, LOST, 11.0), (LOST, RECEIVING, 11.5)]


def test_device_strings_bind_loopback_by_default():
    assert normalize_device("udpin:14550") == "udpin:127.0.0.1:14550"
    assert normalize_device("udpin::14550") == "udpin:127.0.0.1:14550"
    assert normalize_device("udpin:0.0.0.0:14550") == "udpin:0.0.0.0:14550"  # only when asked
    assert normalize_device("tcp:127.0.0.1:5760") == "tcp:127.0.0.1:5760"


# ----------------------------------------------------------------------------- end to end

def test_sender_cli_to_replay_receiver_matches_offline(flight_dir):
    d, tlog, run = flight_dir
    port = free_port()
    cfg = ReplayConfig(telemetry=f"udpin:127.0.0.1:{port}", until_s=40, idle_end_s=3.0, first_packet_timeout_s=40,
                       show_table=False)
    th, box = _in_thread(replay, run, cfg, protocols.get)
    wait_bound(port)
    r = run_cli("telemetry", "send", tlog, "--to", f"udpout:127.0.0.1:{port}", "--speed", "3", "--json", timeout=60)
    assert r.returncode == 0, r.stderr
    sent = json.loads(r.stdout)
    th.join(45)
    assert not th.is_alive() and "error" not in box, box.get("error")
    res = box["result"]
    offline = read_tlog(tlog)
    # every message arrived, none dropped
    assert sum(res["received"].values()) == sent["packets"] == sum(offline.messages.values())
    assert res["received"] == offline.messages
    assert res["dropped"]["lost"] == 0 and res["dropped"]["duplicates"] == 0 and res["dropped"]["bad_data"] == 0
    assert res["frames"]["placed"] == 37 and res["end_reason"] == "all frames replayed"
    ref = offline_track_distances(run, tlog, 37)
    live = [f["tracks_m"] for f in res["per_frame"]]
    assert [sorted(x) for x in live] == [sorted(x) for x in ref]
    for a, b in zip(live, ref):
        for k in a:
            assert a[k] == pytest.approx(b[k], abs=1e-9)
    # the live distances match the ground truth's recorded distances (same telemetry)
    assert abs(res["metrics"]["live_minus_recorded_distance_m"]["max"]) < 1e-6
    rows = {b["bin"]: b for b in res["metrics"]["per_bin"]}
    assert res["metrics"]["n_gt"] == sum(b["n"] for b in rows.values()) > 0
    # character 3 (never detected) stands furthest: the furthest bin has rate 0
    far = max(res["metrics"]["per_bin"], key=lambda b: b["lo_m"])
    assert far["detection_rate"] == 0.0
    assert json.loads((run / "replay.json").read_text())["frames"]["placed"] == 37
    g = {x["character_id"]: x for x in res["per_frame"][0]["gt"]}
    assert g[1]["intent_pred"] == "go away" and g[2]["intent_pred"] is None and g[1]["intent"] == "come to me"
    assert g[1]["detected"] and not g[3]["detected"] and g[1]["visible_kpts"] == 17


def test_replay_cli_from_tlog_file_with_rerun(flight_dir, tmp_path):
    d, tlog, run = flight_dir
    rrd = tmp_path / "replay.rrd"
    r = run_cli("replay", "--run", run, "--telemetry", tlog, "--speed", "20", "--rerun", "save", rrd, "--json",
                timeout=120)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["frames"]["placed"] == 37
    ref = offline_track_distances(run, tlog, 37)
    for f, b in zip(res["per_frame"], ref):
        assert f["tracks_m"] == pytest.approx(b, abs=1e-9)
    assert res["metrics"]["detection_rate"] == pytest.approx(
        sum(len(f["tracks_m"]) for f in res["per_frame"]) / res["metrics"]["n_gt"])
    from rangebench.viz.recording import read_entities

    ents = {k.lstrip("/"): v for k, v in read_entities(rrd).items()}
    assert ents["world/camera"]["rows"] >= 37 and ents["world/camera/image/det/boxes"]["rows"] == 37
    assert ents["metrics/frame/live_altitude_m"]["rows"] == 37 and ents["world/camera/image/video"]["static"]


def test_faults_loss_duplicates_garbage_and_silence(tmp_path):
    """5 s of telemetry at 1x with 20% loss, 10% duplicates, 5% swapped, garbage datagrams and a 3 s
    silence: the replay keeps going, reports stale -> receiving and the drop counts."""
    tlog = write_tlog(tmp_path / "f.tlog", flight(5.0))
    run = make_run(tmp_path / "run", tlog, n_frames=61)  # frames 0-5.0 s
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "rangebench.commands.cli", "replay", "--run", str(run), "--telemetry",
                             f"udpin:127.0.0.1:{port}", "--until-s", "40", "--idle-end-s", "5", "--json"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_bound(port)
        sent = send_tlog(tlog, f"udpout:127.0.0.1:{port}", speed=1.0,
                         faults=FaultPlan(loss=0.2, duplicate=0.1, reorder=0.05, garbage_every=9,
                                         silence_s=(1.0, 3.0), seed=4))
        out, err = proc.communicate(timeout=45)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    res = json.loads(out)
    dr = res["dropped"]
    assert sent["duplicated"] > 0 and dr["duplicates"] == sent["duplicated"]
    # sequence gaps (with wrap-around estimated from the packet rate over the silence)
    assert 0.85 * sent["skipped"] <= dr["lost"] <= 1.15 * sent["skipped"] and dr["reordered"] > 0
    assert sum(dr["lost_by_component"].values()) == dr["lost"] and dr["lost_by_component"]["1/154"] > 0
    assert dr["bad_data"] == sent["garbage"] and dr["garbage_bytes"] > 0  # one damaged stretch per garbage datagram
    assert sum(res["received"].values()) == sent["packets"]  # every packet that was sent arrived, exactly once
    changes = [(c["from"], c["to"]) for c in res["link_changes"]]
    assert ("waiting", "receiving") in changes and ("receiving", "stale") in changes and ("stale", "receiving") in changes
    assert res["end_reason"] == "all frames replayed"
    f = res["frames"]
    assert f["in_gap"] >= 25 and f["placed"] >= 20 and sum(v for k, v in f.items() if k != "total") == 61
    # placed frames use interpolation over lost samples: the smooth flight keeps them close
    ref = offline_track_distances(run, tlog, 61)
    for fr in res["per_frame"]:
        for k, v in fr["tracks_m"].items():
            assert v == pytest.approx(ref[fr["frame"]][k], abs=0.2)


def test_mavplayback_peer(flight_dir):
    """pymavlink's own mavplayback.py (a Tk program, under xvfb-run) plays the tlog."""
    d, tlog, run = flight_dir
    xvfb = shutil.which("xvfb-run")
    player = Path(sys.executable).parent / "mavplayback.py"
    if xvfb is None:
        pytest.skip("xvfb-run is not installed (apt-get install -y xvfb, see scripts/setup.sh)")
    if not player.exists():
        pytest.skip(f"{player} not found (it ships with pymavlink)")
    pytest.importorskip("tkinter", reason="mavplayback.py is a Tk program and this Python has no tkinter")
    port = free_port()
    out = d / "mavplayback_run"
    shutil.copytree(run, out)
    cfg = ReplayConfig(telemetry=f"udpin:127.0.0.1:{port}", until_s=40, idle_end_s=3.0, first_packet_timeout_s=40,
                       show_table=False)
    th, box = _in_thread(replay, out, cfg, protocols.get)
    wait_bound(port)
    proc = subprocess.Popen([xvfb, "-a", "timeout", "30", sys.executable, str(player), "--out", f"127.0.0.1:{port}",
                             "--fgout", f"127.0.0.1:{free_port()}", str(tlog)], cwd=d,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        th.join(40)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(10)
    assert not th.is_alive() and "error" not in box, box.get("error")
    res = box["result"]
    offline = read_tlog(tlog)
    # mavplayback.py never sends a log's very last message (its loop stops after reading
    # it), here the final GIMBAL_DEVICE_ATTITUDE_STATUS; everything else arrives.
    assert sum(res["received"].values()) == sum(offline.messages.values()) - 1
    assert res["received"]["GLOBAL_POSITION_INT"] == offline.messages["GLOBAL_POSITION_INT"]
    assert res["dropped"]["lost"] == 0 and res["frames"]["placed"] == 37
    ref = offline_track_distances(run, tlog, 37)
    for fr in res["per_frame"][:36]:  # frame 36 (t = 3.0 s) uses the last sample
        assert fr["tracks_m"] == pytest.approx(ref[fr["frame"]], abs=1e-9)


def test_replay_scores_through_the_run_protocol(flight_dir, tmp_path):
    """The same run replayed as a Resort run (no ground truth): one subject per frame, the
    clip's central-person track, its live distance that of the tracked detection; as a
    Park run it scores the three ground-truth characters instead."""
    from rangebench.detect import from_coco_results
    from rangebench.track import central_track

    d, tlog, run = flight_dir
    res_run = tmp_path / "resort"
    shutil.copytree(run, res_run)
    (res_run / "ground_truth.json").unlink()
    (res_run / "replay.json").unlink(missing_ok=True)
    man = json.loads((res_run / "manifest.json").read_text())
    (res_run / "manifest.json").write_text(json.dumps({**man, "protocol": "resort", "intent": "come to me"}))
    res = replay(res_run, ReplayConfig(telemetry=str(tlog), speed=50, show_table=False), protocols.get)
    assert res["protocol"] == "resort" and res["frames"]["placed"] == 37
    dets = from_coco_results(json.loads((run / "detections.json").read_text()))
    track = central_track([dets.get(i) for i in range(37)], (W, H))
    ref = offline_track_distances(run, tlog, 37)
    for fr, j in zip(res["per_frame"], track):
        (subject,) = fr["gt"]
        assert subject["character_id"] == 0 and subject["intent"] == "come to me"
        assert subject["detected"] == (j is not None)
        tid = str(int(dets[fr["frame"]].track_id[j]))
        assert subject["distance_m"] == pytest.approx(ref[fr["frame"]][tid], abs=1e-9)
    assert res["metrics"]["n_gt"] == 37 and res["metrics"]["detection_rate"] == 1.0
    park = replay(run, ReplayConfig(telemetry=str(tlog), speed=50, show_table=False), protocols.get)
    assert park["protocol"] == "park" and {len(fr["gt"]) for fr in park["per_frame"]} == {3}


def test_frames_eval_did_not_sweep_are_not_counted_as_misses(flight_dir, tmp_path):
    """A run evaluated with ``--stride 3``: replay scores only the frames eval swept (the
    stride its eval manifest records); the others are counted as not evaluated, so the
    detection rate is the one of the swept frames (2 of 3 characters), not diluted."""
    d, tlog, run = flight_dir
    strided = tmp_path / "strided"
    shutil.copytree(run, strided)
    (strided / "replay.json").unlink(missing_ok=True)
    rows = json.loads((run / "detections.json").read_text())
    (strided / "detections.json").write_text(json.dumps([r for r in rows if r["image_id"] % 3 == 0]))
    (strided / "eval_manifest.json").write_text(json.dumps({"detections_cache": {"key": {"stride": 3}}}))
    full = replay(run, ReplayConfig(telemetry=str(tlog), speed=50, show_table=False), protocols.get)
    res = replay(strided, ReplayConfig(telemetry=str(tlog), speed=50, show_table=False), protocols.get)
    assert full["frames"]["placed"] == 37 and full["frames"]["not_evaluated"] == 0
    assert (res["frames"]["placed"], res["frames"]["not_evaluated"]) == (13, 24)
    assert [fr["frame"] for fr in res["per_frame"]] == list(range(0, 37, 3))
    assert res["metrics"]["detection_rate"] == pytest.approx(2 / 3)
    assert full["metrics"]["detection_rate"] == pytest.approx(2 / 3)
    (strided / "eval_manifest.json").write_text(json.dumps({"detections_cache": {"key": {"stride": 0}}}))
    with pytest.raises(RangebenchError, match="eval_manifest.json"):
        replay(strided, ReplayConfig(telemetry=str(tlog), speed=50, show_table=False), protocols.get)


def test_replay_bad_run_folder_one_line(flight_dir, tmp_path):
    d, tlog, run = flight_dir
    bad = tmp_path / "bad"
    shutil.copytree(run, bad)
    (bad / "detections.json").unlink()
    r = run_cli("replay", "--run", bad, "--telemetry", tlog, "--json", timeout=60)
    assert r.returncode == 1 and r.stdout == ""
    assert r.stderr.strip().splitlines()[-1] == f"error: {bad / 'detections.json'}: detections (run `rangebench eval` first) not found"
    cam = json.loads((run / "camera.json").read_text())
    shutil.copy(run / "detections.json", bad / "detections.json")
    del cam["geo_ref"]
    (bad / "camera.json").write_text(json.dumps(cam))
    with pytest.raises(RangebenchError, match=r"camera.json: geo_ref: expected"):
        replay(bad, ReplayConfig(telemetry=str(tlog), show_table=False), protocols.get)


def test_tcp_link(tmp_path):
    """tcpin: listener + tcp: sender (pymavlink's stream parser path)."""
    from rangebench.telemetry.live import MavlinkSource

    tlog = write_tlog(tmp_path / "t.tlog", flight(0.5))
    port = free_port()
    src = MavlinkSource(f"tcpin:127.0.0.1:{port}")
    try:
        th, box = _in_thread(send_tlog, tlog, f"tcp:127.0.0.1:{port}", speed=10)
        msgs, t0 = [], time.monotonic()
        n = sum(read_tlog(tlog).messages.values())
        while time.monotonic() - t0 < 10 and len(msgs) < n:
            msgs += src.poll(0.05)
        th.join(10)
    finally:
        src.close()
    assert box["result"]["packets"] == n == len(msgs) == 66
    assert src.stats.received["GLOBAL_POSITION_INT"] == 16 and src.stats.lost == 0


def test_serial_link_on_a_pty(tmp_path):
    """A serial device string (here a pseudo-terminal) through pymavlink + pyserial."""
    pytest.importorskip("serial")
    from rangebench.telemetry import encode_tlog
    from rangebench.telemetry import mavlink as mv
    from rangebench.telemetry.live import MavlinkSource

    master, slave = os.openpty()
    src = MavlinkSource(f"{os.ttyname(slave)},115200")
    try:
        data = encode_tlog(flight(0.2))
        recs = mv.frame_tlog(data).records
        os.write(master, b"\x00garbage\xfd\x05" + b"".join(bytes(r.msg.get_msgbuf()) for r in recs))
        msgs, t0 = [], time.monotonic()
        while time.monotonic() - t0 < 5 and len(msgs) < len(recs):
            msgs += src.poll(0.05)
    finally:
        src.close()
        os.close(master)
        os.close(slave)
    # the stray magic byte in the garbage does not swallow the first real packet
    assert [m.get_type() for m in msgs] == [r.msg.get_type() for r in recs]
    assert src.stats.bad_data == 1 and src.stats.garbage_bytes == 10
