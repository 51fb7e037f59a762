"""Past one machine: units of work on worker processes and Ray give the same outputs as a
serial run, a killed worker's unit is redone, a unit failing twice is named (issue 14).

One tiny procedural park (2 sequences x 20 frames at 640x360) is rendered serially and
sharded; the Ray tests start a local cluster of 2 CPUs and are skipped without the extra."""

from __future__ import annotations

import hashlib
import os
import signal
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from rangebench import protocols
from rangebench.errors import RangebenchError
from rangebench.schedule import Unit, UnitFailed, UnitFiles, Workers, ray_available, run_units, running_marker
from tests.helpers.scenes import park_scene_yaml

TINY = park_scene_yaml("scalepark", seed=5, sequence_length=20, n_sequences=2, extent_m=100, texel_m=0.5, n_trees=6,
                       speed_mps=3.0, altitude_m=15, pitch_deg=-30)
SIZE = (640, 360)
FRAMES = 40
needs_ray = pytest.mark.skipif(not ray_available(), reason="the Ray extra is not installed (pip install '.[ray]')")


def sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# ----------------------------------------------------------------------------- the runner itself


def square(x):
    return x * x


def fail_first(flag_dir, x):
    """Fails on its first attempt (leaves a flag), succeeds on the second."""
    flag = Path(flag_dir) / f"tried_{x}"
    if not flag.exists():
        flag.write_text("1")
        raise RuntimeError(f"first try of {x}")
    return x + 100


def always_fails(x):
    raise ValueError(f"bad input {x}")


def slow_square(x, seconds):
    time.sleep(seconds)
    return x * x


@pytest.mark.parametrize("workers", [Workers(), Workers(processes=2)], ids=["serial", "processes"])
def test_results_in_unit_order_and_one_retry(tmp_path, workers):
    # unit 0 is the slowest: it finishes last, its result still comes first
    units = [Unit("u0", slow_square, (3, 1.0), 1)] + [Unit(f"u{k}", square, (k,), 1) for k in range(1, 4)]
    units.append(Unit("flaky", fail_first, (str(tmp_path), 7), 1))
    seen = []
    res = run_units(units, workers, on_done=lambda r: seen.append(r.key))
    assert [r.value for r in res] == [9, 1, 4, 9, 107]
    assert [r.attempts for r in res] == [1, 1, 1, 1, 2]
    assert sorted(seen) == sorted(u.key for u in units)
    if workers.parallel:
        assert seen[-1] == "u0" or seen[-2] == "u0"  # ran beside the others, not first in line
        assert all(r.worker.split(":")[-1] != str(os.getpid()) for r in res)


def test_unit_failing_twice_names_unit_and_cause():
    units = [Unit("a", slow_square, (2, 1.0)), Unit("frames 20-39", always_fails, (5,)), Unit("c", square, (3,))]
    done = []
    with pytest.raises(UnitFailed, match=r"^unit frames 20-39 failed 2 times; last cause: ValueError: bad input 5$"):
        run_units(units, Workers(processes=2), on_done=lambda r: done.append(r.key))
    assert done == ["a"]  # what finished was handed over before the error
    assert isinstance(UnitFailed("x"), RangebenchError)


def _freeze_and_kill(pid: int, delay_s: float) -> None:
    """SIGSTOP ``pid`` at once (so its unit cannot finish however fast the machine), then SIGKILL
    it ``delay_s`` later: the kill always lands mid-unit."""
    os.kill(pid, signal.SIGSTOP)
    time.sleep(delay_s)
    os.kill(pid, signal.SIGKILL)


def _kill_when_started(running_dir, key, delay_s=0.5, attempt=1, timeout_s=60):
    """Kill the worker that runs ``key`` as soon as its running marker appears (see ``_freeze_and_kill``)."""
    out = {}

    def watch():
        marker = running_marker(running_dir, key, attempt)
        t0 = time.monotonic()
        while not marker.exists() and time.monotonic() - t0 < timeout_s:
            time.sleep(0.005)
        pid = int(marker.read_text().split()[0])
        out["pid"] = pid
        _freeze_and_kill(pid, delay_s)

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    return t, out


def test_unit_files_resume_only_the_units_with_a_missing_file(tmp_path):
    """The store render, place and sweep share: a unit is finished when all its files
    are there; open() records the key; clear() removes the folder."""
    store = UnitFiles(tmp_path / "units", key_file="run.json").open({"fingerprint": "abc"})
    assert (tmp_path / "units" / "run.json").read_text().count("abc") == 1
    units = [Unit(f"u{k}", len, (str(store.path(f"u{k}.npy")),)) for k in range(3)]
    files = lambda u: (u.args[0], Path(u.args[0]).with_suffix(".json"))  # noqa: E731
    for name in ("u0.npy", "u0.json", "u1.npy", "u2.json"):  # u1 and u2 were cut short
        store.path(name).write_text("x")
    assert [u.key for u in store.todo(units, files)] == ["u1", "u2"]
    assert store.running == tmp_path / "units" / "running"
    store.clear()
    assert not (tmp_path / "units").exists() and [u.key for u in store.todo(units, files)] == ["u0", "u1", "u2"]


def test_killed_worker_unit_is_redone(tmp_path):
    units = [Unit(f"u{k}", slow_square, (k, 1.5), 1) for k in range(3)]
    t, out = _kill_when_started(tmp_path, "u1")
    res = run_units(units, Workers(processes=2), running_dir=tmp_path)
    t.join(5)
    assert [r.value for r in res] == [0, 1, 4]
    assert res[1].attempts == 2 and res[1].worker.split(":")[-1] != str(out["pid"])


def test_bad_worker_options():
    with pytest.raises(RangebenchError, match="processes: must be >= 1, got 0"):
        Workers(processes=0)
    with pytest.raises(RangebenchError, match="ray: expected 'auto' or a cluster address"):
        Workers(ray=" ")


# ----------------------------------------------------------------------------- GPUs per worker


def test_device_for_worker_is_round_robin_or_pinned():
    from rangebench.schedule import device_for_worker

    assert [device_for_worker("cuda", k, 2) for k in range(5)] == ["cuda:0", "cuda:1", "cuda:0", "cuda:1", "cuda:0"]
    assert [device_for_worker("cuda", k, 3) for k in (2, 3, 7)] == ["cuda:2", "cuda:0", "cuda:1"]
    assert device_for_worker("cuda", 0, 1) == "cuda:0"  # a Ray task sees only its own GPU
    assert [device_for_worker("cuda:1", k, 2) for k in range(3)] == ["cuda:1"] * 3
    assert device_for_worker("cpu", 3, 0) == "cpu"
    with pytest.raises(RangebenchError, match=r"^--device cuda: no CUDA device visible to worker 1$"):
        device_for_worker("cuda", 1, 0)
    with pytest.raises(RangebenchError, match=r"^--device cuda:2: worker 0 sees 2 CUDA device\(s\) \(cuda:0-1\)$"):
        device_for_worker("cuda:2", 0, 2)


def worker_slot(_):
    from rangebench.schedule import worker_index

    return worker_index()


def test_local_workers_know_their_slot():
    units = [Unit(f"u{k}", worker_slot, (k,)) for k in range(2)]
    assert [r.value for r in run_units(units, Workers(processes=2))] == [0, 1]  # one unit to each idle worker
    assert [r.value for r in run_units(units)] == [0, 0]


def test_resolve_device():
    from rangebench.detect.device import check_cuda_here, parse_device, resolve_device

    assert parse_device(" CUDA:1 ") == "cuda:1" and resolve_device("cpu", "torch") == ("cpu", None)
    used, note = resolve_device("cuda:0", "openvino")
    assert used == "cpu" and note == ("--device cuda:0: the openvino backend runs on the CPU here; the detector "
                                      "stays on the CPU (--backend torch runs it on the GPU)")
    assert resolve_device("cuda", "torch", on_ray=True) == ("cuda", None)  # the cluster's GPUs, not this machine's
    with pytest.raises(RangebenchError, match=r"^--device cuda:1 with --ray: Ray gives each task its own GPU"):
        resolve_device("cuda:1", "torch", on_ray=True)
    with pytest.raises(RangebenchError, match=r"^--device: expected cpu, cuda or cuda:N, got 'gpu0'$"):
        parse_device("gpu0")
    check_cuda_here("cuda:1", 2)
    with pytest.raises(RangebenchError, match=r"^--device cuda:2: this machine has 2 CUDA device\(s\) \(cuda:0-1\)$"):
        check_cuda_here("cuda:2", 2)
    with pytest.raises(RangebenchError, match=r"^--device cuda: no CUDA device on this machine"):
        check_cuda_here("cuda", 0)


def _no_cuda() -> bool:
    import torch

    return not torch.cuda.is_available()


@pytest.mark.skipif(not _no_cuda(), reason="this machine has a CUDA device: the no-GPU error does not apply")
def test_eval_device_cuda_without_a_gpu_is_one_line_before_any_work(tmp_path):
    from tests.helpers.cli import run_cli

    run = tmp_path / "run"
    run.mkdir()
    for device in ("cuda:0", "cuda"):
        r = run_cli("eval", "--run", run, "--backend", "torch", "--device", device, "--workers", "2", timeout=120)
        assert r.returncode == 1
        assert r.stderr.strip().splitlines() == [f"error: --device {device}: no CUDA device on this machine "
                                                 "(torch.cuda.is_available() is False)"]
    assert not list(run.iterdir())  # nothing started, nothing written
    r = run_cli("eval", "--run", run, "--device", "cuda:0", timeout=120)  # OpenVINO: stays on the CPU, says so
    assert "the openvino backend runs on the CPU here; the detector stays on the CPU" in r.stderr
    assert "no CUDA device" not in r.stderr


def test_a_worker_asked_for_a_gpu_without_one_fails_the_unit_with_one_line(monkeypatch):
    from rangebench.detect import DetectorConfig
    from rangebench.detect.run_sweep import worker_detector_device

    assert worker_detector_device(DetectorConfig()) == DetectorConfig()
    if not _no_cuda():
        pytest.skip("this machine has a CUDA device")
    monkeypatch.setenv("RANGEBENCH_WORKER_INDEX", "1")
    with pytest.raises(RangebenchError, match=r"^--device cuda: no CUDA device visible to worker 1$"):
        worker_detector_device(DetectorConfig(backend="torch", device="cuda"))


@needs_ray
def test_ray_without_gpus_refuses_gpu_units_before_any_runs(tmp_path):
    units = [Unit("u0", fail_first, (str(tmp_path), 1))]
    with pytest.raises(RangebenchError, match=r"^ray: auto: --device cuda, but the Ray cluster has no GPUs"):
        run_units(units, Workers(processes=1, ray="auto", gpus_per_unit=1))
    assert not list(tmp_path.iterdir())  # the unit never ran
    assert Workers(processes=2, gpus_per_unit=1).describe()["gpus_per_unit"] == 1


# ----------------------------------------------------------------------------- scenes render


@pytest.fixture(scope="module")
def scene_env(tmp_path_factory):
    from rangebench.scenes import open_scene

    root = tmp_path_factory.mktemp("scale")
    cfg = root / "scalepark.yaml"
    cfg.write_text(TINY)
    t0 = time.perf_counter()
    serial = open_scene(cfg, size=SIZE, frames=FRAMES, root=root / "serial", progress=False)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RANGEBENCH_FOOTAGE", str(root / "serial"))  # place and eval find the serial render
        yield {"root": root, "cfg": cfg, "serial": serial, "serial_s": time.perf_counter() - t0}


def _sharded_render(scene_env, name, workers, kill_unit=None):
    from rangebench.scenes import load_scene_config, open_scene
    from rangebench.scenes.catalog import scene_folder, units_folder

    root = scene_env["root"] / name
    cfg = load_scene_config(scene_env["cfg"])
    folder = scene_folder(cfg, SIZE, FRAMES, root)
    # the render's frame ranges live in .<key>.units (named by the footage, kept until the render is done)
    running = units_folder(folder) / "running"
    watcher = _kill_when_started(running, kill_unit, delay_s=1.0) if kill_unit else None
    foot = open_scene(cfg, size=SIZE, frames=FRAMES, root=root, progress=False, workers=workers)
    if watcher:
        watcher[0].join(5)
        assert "pid" in watcher[1], "the worker to kill was never seen"
    return foot


def _same_footage(a, b):
    assert sha256(a.clip_path) == sha256(b.clip_path)  # byte-identical H.264 clip
    for f in ("clip.tlog", "camera.json", "world.npz", "render_poses.npz"):
        assert sha256(a.folder / f) == sha256(b.folder / f), f


def test_render_on_two_processes_with_a_killed_worker_is_byte_identical(scene_env):
    foot = _sharded_render(scene_env, "w2", Workers(processes=2), kill_unit="frames 20-39")
    _same_footage(scene_env["serial"], foot)
    t = foot.meta["timings"]
    assert t["workers"] == {"kind": "processes", "workers": 2, "threads_per_worker": max(1, os.cpu_count() // 2)}
    rows = {r["unit"]: r for r in t["units"]}
    assert list(rows) == ["frames 0-19", "frames 20-39"]
    assert rows["frames 20-39"]["attempts"] == 2 and rows["frames 0-19"]["attempts"] == 1
    assert all(r["frames"] == 20 and r["seconds"] > 0 for r in rows.values())
    assert foot.meta["color_stats"] == scene_env["serial"].meta["color_stats"]
    assert not list(foot.folder.parent.glob(".*partial")) and not list(foot.folder.parent.glob(".*.units"))
    assert t["units_reused"] == 0


RENDER_AND_DIE = """
import sys
from rangebench.scenes import open_scene, procedural
from rangebench.schedule import Workers
procedural.RENDER_UNIT_FRAMES = 10
open_scene(sys.argv[1], size=(640, 360), frames=40, root=sys.argv[2], progress=False, workers=Workers(processes=2))
"""


def test_killed_render_resumes_with_its_finished_ranges_and_is_byte_identical(scene_env, monkeypatch):
    import subprocess
    import sys

    from rangebench.scenes import load_scene_config, open_scene, procedural
    from rangebench.scenes.catalog import is_rendered, scene_folder, units_folder
    from tests.helpers.cli import ROOT

    root = scene_env["root"] / "resume"
    folder = scene_folder(load_scene_config(scene_env["cfg"]), SIZE, FRAMES, root)
    units = units_folder(folder)
    # the whole command (encoder and both workers) killed as soon as its first 10-frame range is finished
    proc = subprocess.Popen([sys.executable, "-c", RENDER_AND_DIE, str(scene_env["cfg"]), str(root)], cwd=ROOT,
                            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while not procedural.finished_units(units) and proc.poll() is None and time.monotonic() - t0 < 300:
        time.sleep(0.005)
    try:
        os.killpg(proc.pid, signal.SIGSTOP)
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:  # it ended by itself: the assert below shows why
        pass
    proc.wait(30)
    kept = [int(j.stem.split("_")[1]) for j in procedural.finished_units(units)]  # first frames of the ranges
    n_kept = len(kept)
    assert 1 <= n_kept < 4 and not is_rendered(folder), proc.stderr.read().decode()[-2000:]
    monkeypatch.setattr(procedural, "RENDER_UNIT_FRAMES", 10)
    foot = open_scene(scene_env["cfg"], size=SIZE, frames=FRAMES, root=root, progress=False)  # serial resume
    t = foot.meta["timings"]
    assert t["units_reused"] == n_kept
    assert [r["unit"] for r in t["units"]] == [f"frames {a}-{a + 9}" for a in range(0, FRAMES, 10) if a not in kept]
    _same_footage(scene_env["serial"], foot)
    assert foot.meta["color_stats"] == scene_env["serial"].meta["color_stats"]
    assert not units.exists() and not list(folder.parent.glob(".*partial"))  # the dead render's leftovers are gone


@needs_ray
def test_render_on_ray_with_a_killed_worker_is_byte_identical(scene_env):
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=100 * 1024 * 1024)
    try:
        foot = _sharded_render(scene_env, "ray", Workers(ray="auto"), kill_unit="frames 0-19")
    finally:
        ray.shutdown()
    _same_footage(scene_env["serial"], foot)
    rows = {r["unit"]: r for r in foot.meta["timings"]["units"]}
    assert rows["frames 0-19"]["attempts"] == 2
    assert foot.meta["timings"]["workers"]["kind"] == "ray"


# ----------------------------------------------------------------------------- place


def _place(scene_env, name, workers=None, kill_unit=None):
    from rangebench.place import PlaceConfig
    from rangebench.place.run import run_place

    cfg = PlaceConfig(scene=str(scene_env["cfg"]), seed=2, sequences=2, sequence_length=20, characters=3,
                      cutouts=0, body="mannequin", size=SIZE)
    out = scene_env["root"] / "runs" / name
    watcher = _kill_when_started(out / ".segments" / ".running", kill_unit, delay_s=2.0) if kill_unit else None
    summary = run_place(cfg, out, show_progress=False, workers=workers, protocol=protocols.for_scene)
    if watcher:
        watcher[0].join(5)
        assert "pid" in watcher[1], "the worker to kill was never seen"
    return out, summary


@pytest.fixture(scope="module")
def serial_run(scene_env):
    return _place(scene_env, "serial")[0]


def _decoded(path):
    from rangebench.video import iter_frames

    return [f for _, f in iter_frames(path)]


def _same_run(a, b):
    import numpy as np

    assert sha256(a / "ground_truth.json") == sha256(b / "ground_truth.json")
    assert sha256(a / "placements.json") == sha256(b / "placements.json")
    fa, fb = _decoded(a / "composite.mp4"), _decoded(b / "composite.mp4")
    assert len(fa) == len(fb) == FRAMES
    assert all(np.array_equal(x, y) for x, y in zip(fa, fb))


def test_place_on_two_processes_with_a_killed_worker_matches_serial(scene_env, serial_run):
    import json

    out, summary = _place(scene_env, "w2", Workers(processes=2), kill_unit="sequence 1")
    _same_run(serial_run, out)
    units = json.loads((out / "manifest.json").read_text())["timings"]["units"]
    assert [u["unit"] for u in units] == ["sequence 0", "sequence 1"]
    assert [u["attempts"] for u in units] == [1, 2] and all(u["frames"] == 20 for u in units)
    assert summary["timings"]["workers"]["kind"] == "processes"


@pytest.mark.slow  # the Ray backend's kill-and-redo is covered by the render test in the default suite
@needs_ray
def test_place_on_ray_with_a_killed_worker_matches_serial(scene_env, serial_run):
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=100 * 1024 * 1024)
    try:
        out, _ = _place(scene_env, "ray", Workers(ray="auto"), kill_unit="sequence 0")
    finally:
        ray.shutdown()
    _same_run(serial_run, out)


# ----------------------------------------------------------------------------- eval


def _eval(run_dir, workers=None, kill_unit=None):
    from rangebench.detect import DetectorConfig
    from rangebench.evaluate.pipeline import EvalOptions, run_eval

    watcher = None
    if kill_unit:
        watcher = _kill_when_started_glob(run_dir / ".sweep", kill_unit, delay_s=1.0)
    res = run_eval(EvalOptions(run=run_dir, bins="0,10,20,40", detector=DetectorConfig(), rerun=False,
                               progress=False, n_boot=100, workers=workers), protocols.get)
    if watcher:
        watcher[0].join(5)
        assert "pid" in watcher[1], "the worker to kill was never seen"
    return res


def _kill_when_started_glob(sweep_dir, key, delay_s, timeout_s=90):
    """Like ``_kill_when_started`` for a unit whose running folder is under an unknown key digest."""
    out = {}

    def watch():
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            found = list(Path(sweep_dir).glob("*/running"))
            if found and running_marker(found[0], key).exists():
                pid = int(running_marker(found[0], key).read_text().split()[0])
                out["pid"] = pid
                _freeze_and_kill(pid, delay_s)
                return
            time.sleep(0.005)

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    return t, out


def _metrics_without_timings(run_dir):
    import json

    m = json.loads((run_dir / "metrics.json").read_text())
    m.pop("timings")
    m.pop("run")
    return m


def test_eval_sweep_on_two_processes_with_a_killed_worker_matches_serial(scene_env, serial_run):
    import json
    import shutil

    a, b = scene_env["root"] / "eval_serial", scene_env["root"] / "eval_w2"
    shutil.copytree(serial_run, a)
    shutil.copytree(serial_run, b)
    _eval(a)
    _eval(b, Workers(processes=2), kill_unit="frames 20-39")
    assert sha256(a / "detections.json") == sha256(b / "detections.json")
    assert json.loads((a / "detections.json").read_text())  # something was detected to compare
    assert _metrics_without_timings(a) == _metrics_without_timings(b)
    rec = json.loads((b / "eval_manifest.json").read_text())["sweep_scale_out"]
    assert [u["unit"] for u in rec["units"]] == ["frames 0-19", "frames 20-39"]
    assert [u["attempts"] for u in rec["units"]] == [1, 2]
    assert not (b / ".sweep").exists()  # unit files removed once detections.json holds them


def test_units_folder_has_one_live_owner(tmp_path):
    import subprocess
    import sys

    from rangebench.scenes.catalog import OWNER, claim_units, units_folder

    folder = tmp_path / "park" / "abc123"
    units = claim_units(folder)
    assert units == units_folder(folder) == tmp_path / "park" / ".abc123.units"
    assert (units / OWNER).read_text().split() == [str(os.getpid())]
    assert claim_units(folder) is None  # a live render owns it: another keeps its ranges to itself
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (units / OWNER).write_text(dead.stdout)
    (units / "frames_000000.npy").write_bytes(b"x")
    assert claim_units(folder) == units and (units / "frames_000000.npy").exists()  # a killed render's, taken over
    (units / OWNER).write_text(dead.stdout)
    assert claim_units(folder, fresh=True) == units and sorted(p.name for p in units.iterdir()) == [OWNER]


def test_a_render_without_disk_room_for_its_frames_says_so_and_does_not_keep_them(tmp_path, monkeypatch):
    from rangebench import progress
    from rangebench.scenes import procedural

    job = SimpleNamespace(n=40, cam=SimpleNamespace(width_px=640, height_px=360), cfg=SimpleNamespace(name="scalepark"))
    assert procedural._room_to_keep(job, tmp_path)  # 27.6 MB of raw frames
    said = []

    class Notes(progress.Reporter):
        def message(self, text):
            said.append(text)

    old = progress.configure(Notes())
    try:
        monkeypatch.setattr(procedural, "KEEP_MARGIN_BYTES", 1 << 62)
        assert not procedural._room_to_keep(job, tmp_path)
    finally:
        progress.configure(old)
    assert len(said) == 1 and said[0].startswith("render scalepark: ") and said[0].endswith(
        "the raw frames need 0.03 GB: each range is deleted once encoded, so a killed render starts again")


def test_kept_ranges_are_reused_only_for_the_same_unit_size(tmp_path, monkeypatch):
    import json

    import numpy as np

    from rangebench.scenes import procedural

    cam = object()
    job = SimpleNamespace(n=40, cfg=None, cam=cam, cam_full=cam)
    stats = {"mean": np.array([1.5, 2.25, 3.125], np.float32), "std": np.array([0.1, 0.2, 0.3], np.float32)}
    value = {"start": 0, "stop": 20, "blur": [0.5] * 20, "stats": [stats], "timings": {}, "cpu_s": 1.0, "setup_s": 0.0}
    np.save(tmp_path / "frames_000000.npy", np.zeros((20, 2, 2, 3), np.uint8))
    (tmp_path / "frames_000000.json").write_text(json.dumps(procedural._unit_record(value)))
    reused = procedural._reused_units(procedural.render_units(job, tmp_path), tmp_path)
    assert list(reused) == [0] and reused[0]["blur"] == value["blur"]
    assert all(np.array_equal(reused[0]["stats"][0][k], stats[k]) and reused[0]["stats"][0][k].dtype == np.float32
               for k in ("mean", "std"))
    monkeypatch.setattr(procedural, "RENDER_UNIT_FRAMES", 10)
    assert procedural._reused_units(procedural.render_units(job, tmp_path), tmp_path) == {}  # frames 0-9 now
