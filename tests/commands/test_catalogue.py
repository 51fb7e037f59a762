"""The bad-input catalogue of issue 17 as tests: each case runs the real CLI on one bad
input or fault and asserts the exit code, ONE line on stderr naming the file or field
and what is wrong, and that nothing written before (a run folder, earlier eval outputs,
the input itself) changed. ``docs/reliability.md`` lists every case with its message."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pytest

from rangebench import protocols
from tests.helpers.cli import run_cli
from tests.helpers.evalscene import build_run

BINS = "0,5,10,20,30,inf"


def snapshot(root: Path) -> dict[str, str]:
    """SHA-256 of every file under ``root`` (relative path -> digest)."""
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def evaluated_run(tmp_path_factory):
    """A tiny real run folder, evaluated once (its outputs are the 'earlier outputs')."""
    run = tmp_path_factory.mktemp("catalogue") / "run"
    build_run(run, n_frames=3)
    r = run_cli("eval", "--run", run, "--bins", BINS, "--no-full-frame", "--no-rerun", "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    return run


def _tlog(d: Path) -> Path:
    from rangebench.telemetry import write_tlog
    from rangebench.types import TelemetrySample

    return write_tlog(d / "f.tlog", [TelemetrySample(t_s=0.1 * i, lat_deg=47.0, lon_deg=8.0, rel_alt_m=30.0)
                                     for i in range(10)])


def _hostile_tlog(d: Path) -> Path:
    from tests.helpers.mavlink_bytes import with_fields

    p = _tlog(d)
    p.write_bytes(with_fields(p.read_bytes(), [("GLOBAL_POSITION_INT", k, "lat", 2**31 - 1) for k in range(10)]))
    return p


def _manifest_with(run: Path, **fields) -> Path:
    man = json.loads((run / "manifest.json").read_text())
    (run / "manifest.json").write_text(json.dumps(dict(man, **fields)))
    return run


def _reencoded(run: Path, codec: str) -> Path:
    """The run's composite re-encoded with another codec (same frames)."""
    import av

    from rangebench.video import iter_frames

    frames = [f for _, f in iter_frames(run / "composite.mp4")]
    tmp = run / "re.mp4"
    with av.open(str(tmp), "w") as c:
        s = c.add_stream(codec, rate=30)
        s.width, s.height, s.pix_fmt = frames[0].shape[1], frames[0].shape[0], "yuv420p"
        for f in frames:
            for p in s.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    tmp.replace(run / "composite.mp4")
    return run


def _evil_pt(d: Path) -> Path:
    """A .pt whose pickle would create ``d/CODE_RAN`` (the snapshot check sees it)."""
    import torch

    from tests.helpers.payload import Payload

    torch.save({"model": Payload(d / "CODE_RAN")}, d / "evil-pose.pt")
    return d / "evil-pose.pt"


def _raw_pickle_pt(d: Path) -> Path:
    """A .pt written by pickle.dump (no torch zip): loading it would create ``d/CODE_RAN``."""
    import pickle

    from tests.helpers.payload import Payload

    with open(d / "evil-raw.pt", "wb") as f:
        pickle.dump({"model": Payload(d / "CODE_RAN")}, f)
    return d / "evil-raw.pt"


def _detection_pt(d: Path) -> Path:
    """An ultralytics detection (not pose) model, built from its yaml (untrained)."""
    from ultralytics import YOLO

    YOLO("yolo11n.yaml").save(str(d / "det.pt"))
    return d / "det.pt"


def _intent_model(d: Path, name: str, module, *, onnx_batch: int | None = None) -> Path:
    """A real foreign intent model (the hands-up rule's sidecar): TorchScript, or ONNX
    exported with a fixed batch of ``onnx_batch`` windows (no dynamic axes; 0: a free
    batch axis)."""
    import warnings

    import torch

    from tests.helpers.intent import sidecar

    p = d / name
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if onnx_batch is None:
            torch.jit.save(torch.jit.script(module), str(p))
        else:
            names = ("kpt_xy", "kpt_conf", "logits", "forecast")
            n = onnx_batch or 2
            torch.onnx.export(module, (torch.zeros(n, 60, 17, 2), torch.zeros(n, 60, 17)), str(p),
                              input_names=list(names[:2]), output_names=list(names[2:]), dynamo=False,
                              dynamic_axes={k: {0: "n"} for k in names} if onnx_batch == 0 else None)
    sidecar(p)
    return p


def _nan_module():
    import torch

    class NaNLogits(torch.nn.Module):
        """Logits 0/0 = NaN for every window (a model broken by a bad export or training)."""

        def forward(self, xy, conf):
            z = xy.mean(dim=(1, 2, 3))[:, None] * 0.0
            return torch.cat([z, z], 1) / 0.0, xy[:, -1:].repeat(1, 30, 1, 1)

    return NaNLogits()


def _hands_up_module():
    """tests/intent/test_intent_byo's hands-up rule, each window on its own (that rule fills a
    missing keypoint with the mean over the whole batch, so its answers depend on the
    batch: this one's must not)."""
    import torch

    class HandsUpPerWindow(torch.nn.Module):
        def forward(self, xy, conf):
            y = torch.where(conf > 0, xy[..., 1], xy[..., 1].mean(dim=(1, 2), keepdim=True))
            hip, sh, wr = y[:, :, 11:13].mean(-1), y[:, :, 5:7].mean(-1), y[:, :, 9:11].mean(-1)
            s = ((hip - wr) / (hip - sh + 1e-6)).mean(1) - 1.0  # > 0: wrists above the shoulders
            return torch.stack([4 * s, -4 * s], dim=1), xy[:, -1:].repeat(1, 30, 1, 1)

    return HandsUpPerWindow()


def _nan_checkpoint(d: Path) -> Path:
    """The shipped rangebench intent checkpoint with one weight tensor set to NaN."""
    import torch

    from rangebench.intent.classifier import DEFAULT_CHECKPOINT

    ckpt = torch.load(DEFAULT_CHECKPOINT, map_location="cpu", weights_only=True)
    name = next(k for k, v in ckpt["state_dict"].items() if v.is_floating_point())
    ckpt["state_dict"][name] = torch.full_like(ckpt["state_dict"][name], float("nan"))
    torch.save(ckpt, d / "nan-ckpt.pt")
    return d / "nan-ckpt.pt"


INTENT_EVAL = ["--n-motions", "2", "--views", "2", "--keypoints", "fk"]


def _locked(folder: Path, pid: int | None = None) -> Path:
    """``folder`` with the run-folder lock of a live process (this test's), as another
    `place` or `eval` writing it would hold."""
    import socket

    folder.mkdir(parents=True, exist_ok=True)
    (folder / ".lock").write_text(json.dumps({"pid": pid or os.getpid(), "host": socket.gethostname(),
                                              "command": "place", "argv": "rangebench place --out x",
                                              "since": "2026-12-22 02:00:00 UTC"}))
    return folder


def _place_over_another_run(d: Path) -> list:
    """`place` into its default folder (no --out), which holds a finished run of other
    options: refused before the footage is rendered (RANGEBENCH_FOOTAGE stays empty)."""
    _write(d / "runs" / "park_seed0_384x216" / "manifest.json", json.dumps({"config_fingerprint": "0ther"}))
    return ["place", "--scene", "park", "--sequences", "1", "--size", "384x216"]


def _foreign_npz(path: Path) -> Path:
    """A user's own .npz (not a rangebench motion)."""
    import numpy as np

    np.savez(path, weights=np.arange(5.0))
    return path


SRT_OK = ("1\n00:00:00,000 --> 00:00:00,033\nFrameCnt: 1 [latitude: 47.0] [longitude: 8.0] [rel_alt: 40.0]\n\n"
          "2\n00:00:00,033 --> 00:00:00,066\nFrameCnt: 2 [latitude: 47.0] [longitude: 8.0] [rel_alt: 40.0]\n")


SRT_NO_HEIGHT = ("1\n2017.08.05 14:11:51,393,525\n[latitude : -20.2533] [longtitude : 149.0251] [iso : 100]\n\n"
                 "2\n2017.08.05 14:11:52,393,525\n[latitude : -20.2534] [longtitude : 149.0251] [iso : 100]\n")


def _bvh(d: Path, row: int | None = None, col: int = 0, value: str = "", frames: int | None = None) -> Path:
    """A real 20-frame CMU-named BVH clip; ``row``/``col`` replaced by ``value``, or the
    header's ``Frames:`` set to ``frames``."""
    from tests.helpers.bvh import CMU_NAMES, neutral_motion, write_bvh

    p = d / "clip.bvh"
    write_bvh(p, neutral_motion("dancing", 1, 20, fps=30.0), CMU_NAMES, fps=30.0)
    lines = p.read_text().splitlines()
    first = lines.index("MOTION") + 3
    if row is not None:
        vals = lines[first + row].split()
        vals[col] = value
        lines[first + row] = " ".join(vals)
    if frames is not None:
        lines[first - 2] = f"Frames: {frames}"
    p.write_text("\n".join(lines) + "\n")
    return p


def _odd_bvh(d: Path) -> Path:
    """A BVH in the issue-23 naming whose left forearm and hand are Bone_07, Bone_08."""
    from tests.helpers.bvh import ISSUE, neutral_motion, write_skeleton_bvh

    p = d / "odd.bvh"
    write_skeleton_bvh(p, neutral_motion("dancing", 1, 10, fps=30.0), {**ISSUE, "left_elbow": "Bone_07",
                                                                 "left_wrist": "Bone_08"})
    return p


def _write(path: Path, data) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data) if isinstance(data, bytes) else path.write_text(data)
    return path


def _scene(d: Path, **edits) -> Path:
    """The shipped park scene YAML with top-level or camera fields replaced."""
    import yaml

    from rangebench.env import PROJECT_ROOT

    doc = yaml.safe_load((PROJECT_ROOT / "scenes" / "park.yaml").read_text())
    for k, v in edits.items():
        if k.startswith("camera_"):
            doc["camera"][k[len("camera_"):]] = v
        else:
            doc[k] = v
    return _write(d / "bad.yaml", yaml.safe_dump(doc))


@dataclass
class Case:
    id: str
    make: Callable  # (tmp_dir, run_copy) -> CLI args
    message: str  # regex the one stderr line must match (after 'error: ')
    code: int = 1
    needs_run: bool = False
    env: Callable | None = None  # (tmp_dir) -> extra environment of the command
    progress: bool = False  # the command reports progress on stderr before it fails (those lines are dropped)


# a line of rangebench.progress's plain reporter: "<stage>: 3/40 frames (7%)..." or "<stage>: done ..."
PROGRESS_LINE = re.compile(r"^[^:]+(\([^)]*\))?: (\d+/\d+ |done )")


def _run_with(run: Path, name: str, data) -> Path:
    _write(run / name, data)
    return run


CASES = [
    # --- telemetry
    Case("tlog-truncated", lambda d, r: ["telemetry", "info", _write(d / "t.tlog", _tlog(d).read_bytes()[:-7])],
         r"t\.tlog: truncated: the record at byte \d+ of \d+ is cut short"),
    Case("tlog-garbage", lambda d, r: ["telemetry", "info", _write(d / "t.tlog", "time,lat\n0,47\n" * 40)],
         r"t\.tlog: not a MAVLink telemetry log \(\.tlog\)"),
    Case("tlog-empty", lambda d, r: ["telemetry", "info", _write(d / "t.tlog", b"")], r"t\.tlog: empty file"),
    Case("tlog-all-positions-hostile", lambda d, r: ["telemetry", "info", _hostile_tlog(d)],
         r"f\.tlog: no usable position: 10 message\(s\) had impossible values and were skipped \(first: "
         r"GLOBAL_POSITION_INT\.lat = 214\.7483647 at t=0\.000 s\)"),
    Case("tlog-time-offset-inf", lambda d, r: ["telemetry", "info", _tlog(d), "--time-offset-s", "inf"],
         r"f\.tlog: time offset: expected a finite number of seconds, got inf"),
    Case("srt-no-time-line", lambda d, r: ["telemetry", "info", _write(d / "a.SRT", "1\nno time\n")],
         r"a\.SRT: subtitle 1: no 'HH:MM:SS,mmm --> HH:MM:SS,mmm' time line"),
    Case("srt-no-position", lambda d, r: ["telemetry", "info", _write(d / "a.SRT", "1\n00:00:00,000 --> 00:00:01,000\n"
                                                                      "[rel_alt: 3]\n")],
         r"a\.SRT: subtitle 1 \(t=0\.000 s\): no latitude/longitude"),
    Case("srt-framecnt-1e999-everywhere", lambda d, r: ["telemetry", "info",
                                                         _write(d / "a.SRT", SRT_OK.replace("FrameCnt: 1", "FrameCnt: 1e999")
                                                                .replace("FrameCnt: 2", "FrameCnt: 2e999"))],
         r"a\.SRT: no usable subtitles: all 2 had impossible values \(first: subtitle 1\.framecnt = inf at t=0\.000 s\)"),
    Case("srt-no-height-anywhere", lambda d, r: ["telemetry", "info", _write(d / "m2.SRT", SRT_NO_HEIGHT)],
         r"m2\.SRT: subtitle 1: no height \(expected 'rel_alt: \.\.', 'altitude: \.\.', 'BAROMETER: \.\.', "
         r"'Hb: \.\.' or 'H \.\.m'; no subtitle of the file has one\): give the height flown as altitude_m "
         r"\(--altitude-m\)"),
    Case("srt-altitude-m-nan", lambda d, r: ["telemetry", "info", _write(d / "m2.SRT", SRT_NO_HEIGHT),
                                             "--altitude-m", "nan"],
         r"--altitude-m: expected the height flown above the ground in \(0, 50000\] m, got nan"),
    Case("srt-not-utf8", lambda d, r: ["telemetry", "info", _write(d / "a.SRT", b"\xc3\x28\x00\x01-->")],
         r"a\.SRT: not a text subtitle file \(\.SRT\): it is not UTF-8 or UTF-16 text"),
    Case("srt-bad-utf16", lambda d, r: ["telemetry", "info", _write(d / "a.SRT", b"\xff\xfe\x00\x01-->")],
         r"a\.SRT: not a text subtitle file \(\.SRT\): it is not UTF-16 text \(its byte-order mark says so\)"),
    # --- scene configs
    Case("scene-name-dotdot", lambda d, r: ["scenes", "info", _scene(d, name="..")],
         r"bad\.yaml: name: expected a folder name that does not start with '\.' \(a scene name is no path\), got '\.\.'"),
    Case("scene-name-slash", lambda d, r: ["scenes", "info", _scene(d, name="a/../../x")],
         r"bad\.yaml: name: expected string should match pattern"),
    Case("scene-width-100000", lambda d, r: ["scenes", "info", _scene(d, camera_width_px=100000)],
         r"bad\.yaml: camera\.width_px: expected input should be less than or equal to 8192, got 100000"),
    Case("scene-hfov-word", lambda d, r: ["scenes", "info", _scene(d, camera_dfov_deg="wide")],
         r"bad\.yaml: camera\.dfov_deg: expected input should be a valid number"),
    Case("scene-unknown-field", lambda d, r: ["scenes", "info", _scene(d, colour="red")],
         r"bad\.yaml: colour: unknown field"),
    Case("scene-yaml-broken", lambda d, r: ["scenes", "info", _write(d / "bad.yaml", "name: [unclosed\n")],
         r"bad\.yaml: not valid YAML"),
    # --- flags and limits
    Case("size-100000", lambda d, r: ["scenes", "render", "park", "--size", "100000x100000", "--out", d / "foot"],
         r"--size: 100000x100000 is larger than 8K \(at most 8192 px a side and 35 Mpx, e\.g\. 7680x4320\)"),
    Case("size-word", lambda d, r: ["place", "--size", "big", "--out", d / "run"],
         r"--size: expected WIDTHxHEIGHT such as 3840x2160, got 'big'"),
    Case("geometry-pitch-up", lambda d, r: ["geometry", "--hfov", "72", "--alt", "40", "--pitch", "45"],
         r"--pitch: expected a gimbal pitch below the horizon, -90 <= pitch < 0 degrees \(-90 = straight down\), "
         r"got 45\.0"),
    Case("geometry-alt-nan", lambda d, r: ["geometry", "--hfov", "72", "--alt", "nan"],
         r"--alt: expected a height above ground in \(0, 50000\] m, got nan"),
    Case("bins-million", lambda d, r: ["eval", "--run", r, "--bins", "0.0001m"],
         r"--bins: '0\.0001m' makes 1000000 bins to 100 m, more than 1000; use a step of at least 0\.1 m", needs_run=True),
    Case("bins-word", lambda d, r: ["eval", "--run", r, "--bins", "ten"],
         r"--bins: expected '10m' or comma-separated edges", needs_run=True),
    Case("place-characters-vs-cutouts", lambda d, r: ["place", "--characters", "3", "--cutouts", "4", "--out", d / "o"],
         r"--cutouts"),
    # --- run folders
    Case("place-out-corrupt-manifest", lambda d, r: ["place", "--scene", "park", "--sequences", "1", "--size",
                                                     "384x216", "--out", _write(d / "out" / "manifest.json", "{no").parent],
         r"out/manifest\.json: run manifest is not valid JSON \(.*\); delete or restore the file"),
    Case("place-out-corrupt-state", lambda d, r: ["place", "--scene", "park", "--sequences", "1", "--size", "384x216",
                                                  "--out", _write(d / "out" / ".segments" / "run.json", "[").parent.parent],
         r"out/\.segments/run\.json: resume state of an unfinished run is not valid JSON"),
    Case("place-out-manifest-list", lambda d, r: ["place", "--scene", "park", "--sequences", "1", "--size", "384x216",
                                                  "--out", _write(d / "out" / "manifest.json", "[1, 2]").parent],
         r"out/manifest\.json: run manifest: expected a JSON object, got a list"),
    Case("eval-manifest-list", lambda d, r: ["eval", "--run", _run_with(r, "manifest.json", "[]")],
         r"run/manifest\.json: run manifest: expected a JSON object, got a list", needs_run=True),
    Case("eval-gt-broken", lambda d, r: ["eval", "--run", _run_with(r, "ground_truth.json", "{x")],
         r"run/ground_truth\.json: ground truth is not valid JSON", needs_run=True),
    Case("eval-video-garbage", lambda d, r: ["eval", "--run", _run_with(r, "composite.mp4", b"\x00junk" * 100)],
         r"run/composite\.mp4: ", needs_run=True),
    Case("eval-video-shorter-than-run", lambda d, r: ["eval", "--run", _manifest_with(r, n_frames=6)],
         r"run/composite\.mp4: the video has 3 frames but the run has 6 \(manifest\.json n_frames\): the composite "
         r"is cut short or from another run", needs_run=True),
    Case("eval-video-mpeg4", lambda d, r: ["eval", "--run", _reencoded(r, "mpeg4")],
         r"run/composite\.mp4: is mpeg4 video, which run\.rrd cannot hold \(Rerun plays H\.264 or AV1\): re-encode "
         r"it as H\.264 or pass --no-rerun", needs_run=True),
    Case("eval-no-run", lambda d, r: ["eval", "--run", d / "nothere"], r"nothere: run folder not found"),
    Case("view-rrd-zero-bytes", lambda d, r: ["view", _write(d / "v" / "run.rrd", b"").parent, "--check"],
         r"v/run\.rrd: empty recording \(0 bytes\): the run that wrote it did not finish; rerun it"),
    Case("view-rrd-garbage", lambda d, r: ["view", _write(d / "v" / "run.rrd", b"RRF0" + b"\x01" * 64).parent, "--check"],
         r"v/run\.rrd: rerun rrd verify failed"),
    # --- models
    Case("model-missing", lambda d, r: ["eval", "--run", r, "--model", d / "nothere.pt"],
         r"nothere\.pt", needs_run=True),
    Case("model-runs-code", lambda d, r: ["eval", "--run", r, "--model", _evil_pt(d), "--backend", "torch"],
         r"evil-pose\.pt: this pose model file needs code to load \(posix\.system\), which could run anything; "
         r"refused\. Rerun with --trust-model-code", needs_run=True),
    Case("model-runs-code-openvino", lambda d, r: ["eval", "--run", r, "--model", _evil_pt(d)],
         r"evil-pose\.pt: this pose model file needs code to load", needs_run=True),
    Case("model-raw-pickle", lambda d, r: ["eval", "--run", r, "--model", _raw_pickle_pt(d), "--backend", "torch"],
         r"evil-raw\.pt: this pose model file needs code to load \(posix\.system\), which could run anything; "
         r"refused", needs_run=True),
    Case("model-detection-not-pose", lambda d, r: ["eval", "--run", r, "--model", _detection_pt(d)],
         r"^error: /\S+/det\.pt: a detect model, not a pose model", needs_run=True),
    # --- issue 24: commands that crashed or hung, silent wrong results
    Case("detector-curve-footage-not-rendered", lambda d, r: ["detector-curve", "--backend", "torch", "--scene", "park"],
         r"scene park: footage not rendered yet at \S+/foot/park/\w+ \(run: rangebench scenes render park\)",
         env=lambda d: {"RANGEBENCH_FOOTAGE": str(d / "foot")}),
    Case("place-out-is-a-file", lambda d, r: ["place", "--scene", "park", "--sequences", "1", "--size", "384x216",
                                              "--out", _write(d / "notes.txt", "my notes")],
         r"notes\.txt: is an existing file, not a folder; choose another --out or move the file"),
    Case("workers-0", lambda d, r: ["place", "--workers", "0", "--out", d / "o"],
         r"Invalid value for '--workers': .*1 \(see \S+.* place --help\)", code=2),
    Case("ray-nothing-listening", lambda d, r: ["place", "--ray", "127.0.0.1:1", "--out", d / "o"],
         r"--ray: 127\.0\.0\.1:1: could not reach a Ray cluster \(connection refused\)"),
    Case("eval-manifest-sequences-object", lambda d, r: ["eval", "--run", _manifest_with(
        r, sequences={"0": {"index": 0, "frame_start": 0, "frame_stop": 3}})],
         r"run/manifest\.json: sequences: expected a list of \{index, frame_start, frame_stop\}, got an object",
         needs_run=True),
    Case("eval-manifest-newer-format", lambda d, r: ["eval", "--run", _manifest_with(r, format_version=2)],
         r"run/manifest\.json: format_version 2 is newer than this rangebench reads \(format_version 1\): update "
         r"rangebench to read this run", needs_run=True),
    # --- issue 24: motion import
    Case("import-out-not-npz", lambda d, r: ["avatars", "import", _bvh(d), "--out", _write(d / "notes.txt", "my notes")],
         r"--out \S+/notes\.txt: a motion is written as a \.npz file; give a name ending in \.npz or an existing folder"),
    Case("import-out-foreign-npz", lambda d, r: ["avatars", "import", _bvh(d), "--out", _foreign_npz(d / "mine.npz")],
         r"mine\.npz: exists and is not a rangebench motion; refused to overwrite it \(choose another --out, or pass "
         r"--force to replace it\)"),
    Case("import-out-under-a-file", lambda d, r: ["avatars", "import", _bvh(d), "--out",
                                                  _write(d / "notes.txt", "my notes") / "m.npz"],
         r"notes\.txt: is an existing file, not a folder; choose another --out"),
    Case("motions-out-under-a-file", lambda d, r: ["avatars", "motions", "--intent", "come to me", "--n", "1",
                                                   "--out", _write(d / "notes.txt", "my notes")],
         r"notes\.txt: is an existing file, not a folder; choose another --out"),
    Case("motions-out-holds-a-foreign-file", lambda d, r: ["avatars", "motions", "--intent", "come to me", "--n", "2",
                                                           "--out", _write(d / "mot" / "come_to_me_00001.npz",
                                                                           b"mine").parent],
         r"come_to_me_00001\.npz: exists and is not a rangebench motion; refused to overwrite it"),
    Case("import-rotation-1e308", lambda d, r: ["avatars", "import", _bvh(d, row=3, col=3, value="1e308"),
                                                "--out", d / "m.npz"],
         r"clip\.bvh: MOTION frame 4 \(line 138\): Hips Zrotation = 1e\+308: beyond \+-10000 for a rotation in degrees"),
    Case("import-position-1e308", lambda d, r: ["avatars", "import", _bvh(d, row=3, col=1, value="1e308"),
                                                "--out", d / "m.npz"],
         r"clip\.bvh: MOTION frame 4 \(line 138\): Hips Yposition = 1e\+308: beyond \+-100000 for a position in "
         r"file units"),
    Case("import-rotation-nan", lambda d, r: ["avatars", "import", _bvh(d, row=0, col=10, value="nan"),
                                              "--out", d / "m.npz"],
         r"clip\.bvh: MOTION frame 1 \(line 135\): LeftLeg Xrotation = nan: not a finite number"),
    Case("import-frames-header-short", lambda d, r: ["avatars", "import", _bvh(d, frames=5), "--out", d / "m.npz"],
         r"clip\.bvh: MOTION: the header says 'Frames: 5' but 20 frame rows follow; correct the Frames line \(to 20 "
         r"to import them all\) or cut the extra rows"),
    # --- issue 23: any humanoid BVH
    Case("import-joints-unmapped", lambda d, r: ["avatars", "import", _odd_bvh(d), "--out", d / "m.npz"],
         r"odd\.bvh: no joint found for left_shoulder \(candidates: Shoulder_L, UpperArm_L, Shoulder_R, UpperArm_R\); "
         r"left_elbow \(candidates: LowerArm_R\); left_wrist \(candidates: Hand_R\); joints in the file: .*Bone_07.*; "
         r"name them with --joint-map FILE\.json"),
    Case("import-joint-map-unknown-joint", lambda d, r: ["avatars", "import", _odd_bvh(d), "--out", d / "m.npz",
                                                         "--joint-map", _write(d / "map.json", '{"left_pinky": "B"}')],
         r"map\.json: left_pinky: not a joint the import drives; expected one of: pelvis, left_hip, "),
    # --- issue 24: intent models
    Case("intent-model-nan", lambda d, r: ["intent", "eval", _intent_model(d, "nan.pt", _nan_module()), *INTENT_EVAL,
                                           "--out", d / "ie"],
         r"nan\.pt: the intent model 'hands-up' gave non-finite logits \(\d+ of \d+ values NaN or inf\); its outputs "
         r"cannot be scored", progress=True),
    Case("intent-checkpoint-nan-weights", lambda d, r: ["intent", "eval", _nan_checkpoint(d), *INTENT_EVAL,
                                                        "--out", d / "ie"],
         r"nan-ckpt\.pt: the intent model '\S+' gave non-finite logits \(\d+ of \d+ values NaN or inf\)",
         progress=True),
    # --- issue 24: run folders
    Case("place-out-locked", lambda d, r: ["place", "--scene", "park", "--sequences", "1", "--size", "384x216",
                                           "--out", _locked(d / "out")],
         r"out: in use by another rangebench place \(pid \d+, since 2026-12-22 02:00:00 UTC: rangebench place --out x\); "
         r"one writer at a time: wait for it to finish, or delete \S+/out/\.lock if that process is gone"),
    Case("eval-run-locked", lambda d, r: ["eval", "--run", _locked(r)],
         r"run: in use by another rangebench place \(pid \d+, since", needs_run=True),
    # --- issue 24: order of checks
    Case("place-default-folder-other-options", lambda d, r: _place_over_another_run(d),
         r"runs/park_seed0_384x216: holds a finished run with other options; choose another --out or delete the folder",
         env=lambda d: {"RANGEBENCH_RUNS": str(d / "runs"), "RANGEBENCH_FOOTAGE": str(d / "foot")}),
    Case("model-not-a-model", lambda d, r: ["eval", "--run", r, "--model", _write(d / "m.pt", b"not a model"),
                                            "--backend", "torch"],
         r"m\.pt", needs_run=True),
]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_catalogue_case(case: Case, tmp_path, request):
    run = None
    if case.needs_run:
        run = tmp_path / "run"
        shutil.copytree(request.getfixturevalue("evaluated_run"), run)
    args = case.make(tmp_path, run)
    before = snapshot(tmp_path)
    r = run_cli(*args, timeout=300, env=case.env(tmp_path) if case.env else None)
    assert r.returncode == case.code, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not (case.progress and PROGRESS_LINE.match(ln))]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("error: ") and re.search(case.message, lines[0]), lines[0]
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert snapshot(tmp_path) == before  # nothing written before (nor the input) changed
    if os.environ.get("CATALOGUE_MESSAGES"):  # collect the lines for docs/reliability.md
        with open(os.environ["CATALOGUE_MESSAGES"], "a") as f:
            f.write(json.dumps({"id": case.id, "code": r.returncode, "line": lines[0].replace(str(tmp_path), "...")})
                    + "\n")


def test_import_into_a_folder_writes_the_clip_npz_there(tmp_path):
    """`avatars import clip.bvh --out DIR/` writes DIR/clip.npz (a traceback before); a
    rerun replaces its own output; --force replaces a user's file it would refuse."""
    from rangebench.bodies.motions import is_motion_file, load_motion

    bvh = _bvh(tmp_path)
    (tmp_path / "into").mkdir()
    for _ in range(2):  # the second run overwrites its own output without --force
        r = run_cli("avatars", "import", bvh, "--out", tmp_path / "into", "--json", timeout=300)
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["out"] == str(tmp_path / "into" / "clip.npz")
    assert load_motion(tmp_path / "into" / "clip.npz").n_frames == 20
    foreign = _foreign_npz(tmp_path / "mine.npz")
    r = run_cli("avatars", "import", bvh, "--out", foreign, "--force", timeout=300)
    assert r.returncode == 0, r.stderr
    assert is_motion_file(foreign) and sorted(p.name for p in (tmp_path / "into").iterdir()) == ["clip.npz"]


def test_onnx_intent_model_with_a_fixed_batch_runs_window_by_window(tmp_path):
    """An ONNX intent model exported with a fixed batch of 1 (an onnxruntime traceback
    before) is run one window at a time and scores exactly as the same model with a
    free batch axis; a fixed batch of 3 (windows padded to it) too."""
    reports = {}
    for batch in (0, 1, 3):  # 0: the same rule with its batch axis free
        p = _intent_model(tmp_path, f"hands-b{batch}.onnx", _hands_up_module(), onnx_batch=batch)
        r = run_cli("intent", "eval", p, *INTENT_EVAL, "--out", tmp_path / f"ie{batch}", "--json", timeout=300)
        assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
        reports[batch] = json.loads(r.stdout)
    free = reports[0]
    assert free["n_windows"] == 8 and free["per_class_recall"]["none"] == 1.0
    for batch in (1, 3):
        assert reports[batch]["by_level"] == free["by_level"], batch
        assert reports[batch]["per_class_recall"] == free["per_class_recall"], batch


def test_resumed_adaptive_eval_describes_every_frame_in_its_tiling_summary(tmp_path, monkeypatch):
    """An adaptive eval killed after its first unit of frames and resumed: metrics.json's
    ``tiling`` counts all 6 evaluated frames (it said 4, the resumed units only) and
    equals an undisturbed eval's, first layout (frame 0) included."""
    from rangebench.detect import DetectorConfig, TileConfig
    from rangebench.detect import run_sweep as shard
    from rangebench.detect.adaptive import AdaptiveConfig
    from rangebench.evaluate import pipeline

    monkeypatch.setattr(shard, "SWEEP_UNIT_FRAMES", 2)
    build_run(tmp_path / "ref", n_frames=6)
    shutil.copytree(tmp_path / "ref", tmp_path / "run")
    opts = lambda run: pipeline.EvalOptions(run=run, bins=BINS, tiles=TileConfig(full_frame=False),  # noqa: E731
                                            detector=DetectorConfig(backend="torch"), tiling=AdaptiveConfig(),
                                            rerun=False, progress=False, intent=False)
    want = pipeline.run_eval(opts(tmp_path / "ref"), protocols.get)["tiling"]
    real_save = shard.save_detections

    def save_then_die(path, dets):
        real_save(path, dets)
        raise KeyboardInterrupt  # killed right after the first unit reached the disk

    monkeypatch.setattr(shard, "save_detections", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        pipeline.run_eval(opts(tmp_path / "run"), protocols.get)
    monkeypatch.setattr(shard, "save_detections", real_save)
    shard._tilers.clear()  # a new process: no layouts of the killed one
    pipeline.run_eval(opts(tmp_path / "run"), protocols.get)
    got = json.loads((tmp_path / "run" / "metrics.json").read_text())["tiling"]
    assert want["mode"] == "adaptive" and want["frames_adaptive"] == 6 and want["first_layout"]["frame"] == 0
    assert got == json.loads(json.dumps(want))


def test_second_eval_on_a_run_folder_names_the_first(evaluated_run, tmp_path):
    """Two evals on one run folder (the second crashed with FileNotFoundError
    .eval_staging/run.rrd.partial): the second is refused in one line naming the first's
    pid and command; the first finishes as if alone, and leaves no lock behind."""
    import subprocess
    import time

    run = tmp_path / "run"
    shutil.copytree(evaluated_run, run)
    first = subprocess.Popen([sys.executable, "-m", "rangebench.commands.cli", "eval", "--run", str(run), "--bins",
                              BINS, "--no-full-frame", "--no-rerun", "--no-cache", "--json"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.time()
        while not (run / ".lock").exists() and first.poll() is None and time.time() - t0 < 120:
            time.sleep(0.05)
        assert (run / ".lock").exists(), "the first eval never took the lock"
        r = run_cli("eval", "--run", run, "--bins", BINS, "--no-full-frame", "--no-rerun", "--json", timeout=300)
    finally:
        out, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert r.returncode == 1 and r.stdout == "" and "Traceback" not in r.stderr, r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert line.startswith(f"error: {run}: in use by another rangebench eval (pid {first.pid}, since ")
    assert "--no-cache" in line and line.endswith(f"delete {run / '.lock'} if that process is gone")
    doc = json.loads(out)
    assert not (run / ".lock").exists() and doc["n_frames_evaluated"] == 3 and doc["detections_cached"] is False


def test_a_stale_lock_of_a_dead_process_is_taken_over(evaluated_run, tmp_path):
    """A lock left by a killed writer (its pid is gone) does not block the next eval."""
    import subprocess

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    run = _locked(tmp_path / "run", pid=dead.pid)
    shutil.copytree(evaluated_run, run, dirs_exist_ok=True)
    r = run_cli("eval", "--run", run, "--bins", BINS, "--no-full-frame", "--no-rerun", "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["n_frames_evaluated"] == 3 and doc["detections_cached"] is True and not (run / ".lock").exists()


@pytest.fixture
def read_only_copy(evaluated_run, tmp_path):
    """A copy of the evaluated run in a folder this process cannot write: a read-only
    tmpfs as root (root writes through permission bits), else a chmod."""
    import subprocess

    ro = tmp_path / "ro"
    ro.mkdir()
    mounted = os.geteuid() == 0 and shutil.which("mount") is not None
    if mounted:
        if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(ro)]).returncode != 0:
            pytest.skip("cannot mount a tmpfs here")
    shutil.copytree(evaluated_run, ro / "run")
    if mounted:
        subprocess.run(["mount", "-o", "remount,ro", str(ro)], check=True)
    else:
        for p in [ro / "run", *(ro / "run").rglob("*")]:
            p.chmod(p.stat().st_mode & ~0o222)
    yield ro / "run"
    if mounted:
        subprocess.run(["umount", str(ro)], check=False)
    else:
        for p in [ro / "run", *(ro / "run").rglob("*")]:
            p.chmod(p.stat().st_mode | 0o200)


def test_read_only_run_folder_is_one_line(read_only_copy):
    """eval on a run folder it cannot write (an OSError traceback before): one line naming
    the folder, before any work; nothing in it changed."""
    run = read_only_copy
    before = snapshot(run)
    r = run_cli("eval", "--run", run, "--bins", BINS, "--no-full-frame", "--no-rerun", "--no-cache", timeout=300)
    assert r.returncode == 1 and r.stdout == "" and "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert re.fullmatch(rf"error: {re.escape(str(run))}: run folder is not writable \((Read-only file system|"
                        rf"Permission denied)\); eval writes its outputs there: make it writable or copy the run "
                        rf"to a folder you can write", lines[0]), lines[0]
    assert snapshot(run) == before


def test_demo_run_folder_is_named_by_its_options(tmp_path, monkeypatch):
    """demo.sh's run folder (scripts/demo_plan.py): named by its options, the next free one
    when that holds a run of other options, the same one for the same options (it
    resumes or is a no-op), --out as given; and the plan says which, before any work."""
    import importlib

    from rangebench.commands.place import place_config
    from rangebench.env import PROJECT_ROOT

    monkeypatch.setenv("RANGEBENCH_RUNS", str(tmp_path / "runs"))
    monkeypatch.syspath_prepend(str(PROJECT_ROOT / "scripts"))
    demo = importlib.import_module("demo_plan")
    runs = tmp_path / "runs"
    assert demo.run_folder([]) == (runs / "park_seed0", "named by its options")
    assert demo.run_folder(["--sequences", "1"])[0] == runs / "park_seed0_seq1"
    assert demo.run_folder(["--sequences", "2", "--sequence-length", "30", "--characters", "4", "--size",
                            "640x360"])[0] == runs / "park_seed0_640x360_seq2_len30_c4"
    assert demo.run_folder(["--out", str(tmp_path / "mine")]) == (tmp_path / "mine", "as given (--out)")
    assert demo.run_folder(["--sequences", "many"]) == (None, "place refuses the options")
    # the earlier demo's finished run of other options is kept: the next free folder
    _write(runs / "park_seed0_seq1" / "manifest.json", json.dumps({"config_fingerprint": "0ther"}))
    assert demo.run_folder(["--sequences", "1"]) == (
        runs / "park_seed0_seq1_2", f"{runs / 'park_seed0_seq1'} holds another run (other options): the next free folder")
    # a run of the same options is that folder (place resumes it, or finds it complete)
    same = place_config(**demo.place_options(["--sequences", "1"])).fingerprint()
    _write(runs / "park_seed0_seq1" / "manifest.json", json.dumps({"config_fingerprint": same}))
    assert demo.run_folder(["--sequences", "1"])[0] == runs / "park_seed0_seq1"
    monkeypatch.setattr(demo, "sweep_seconds_per_frame", lambda w, h: {  # the plan, without timing a sweep
        "s_per_frame": 1.0, "cpu_s_per_frame": 1.0, "frames_timed": 1, "tiles": 6, "full_frame": True,
        "backend": "openvino"})
    _write(runs / "park_seed0_seq1" / "manifest.json", json.dumps({"config_fingerprint": "0ther"}))
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        demo.main(["--sequences", "1", "--size", "384x216"])
    assert f"  run folder: {runs / 'park_seed0_384x216_seq1'} (named by its options)" in buf.getvalue()
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        demo.main(["--run-folder", "--sequences", "1"])
    assert buf.getvalue() == f"{runs / 'park_seed0_seq1_2'}\n"


def test_messages_are_listed_in_the_docs():
    """docs/reliability.md lists every catalogue case by id."""
    from rangebench.env import PROJECT_ROOT

    text = (PROJECT_ROOT / "docs" / "reliability.md").read_text()
    missing = [c.id for c in CASES if f"`{c.id}`" not in text]
    assert not missing, missing


def _can_mount_tmpfs() -> str | None:
    """None when this process may mount a tmpfs (root), else why not."""
    if os.geteuid() != 0:
        return "needs root to mount a small tmpfs"
    if not shutil.which("mount"):
        return "no mount command"
    return None


@pytest.mark.slow  # once (of ~20 runs) the CLI did not return within 300 s under a loaded full suite
@pytest.mark.skipif(_can_mount_tmpfs() is not None, reason=str(_can_mount_tmpfs()))
def test_disk_full_is_one_line_and_resumes(tmp_path, monkeypatch):
    """`place` onto a 100 KiB tmpfs: one line naming the folder, no half-written file; the
    same command on a disk with space resumes and gives the same run as an undisturbed one."""
    import subprocess

    from tests.helpers.scenes import TINY_PARK

    (tmp_path / "tinypark.yaml").write_text(TINY_PARK)
    monkeypatch.setenv("RANGEBENCH_FOOTAGE", str(tmp_path / "footage"))
    args = ["place", "--scene", tmp_path / "tinypark.yaml", "--size", "384x216", "--sequences", "1",
            "--characters", "2", "--cutouts", "0", "--body", "mannequin"]
    full = tmp_path / "full"
    assert run_cli(*args, "--out", full, "--json", timeout=300).returncode == 0
    mnt = tmp_path / "small"
    mnt.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=100k", "tmpfs", str(mnt)], check=True)
    try:
        r = run_cli(*args, "--out", mnt / "run", "--json", timeout=300)
        assert r.returncode == 1 and r.stdout == "" and "Traceback" not in r.stderr
        last = r.stderr.strip().splitlines()[-1]
        assert last.startswith(f"error: {mnt / 'run'}: disk full (no space left on the device")
        assert last.endswith("free space and rerun the same command: it resumes where it stopped")
        assert not [p for p in (mnt / "run").rglob("*") if p.name.endswith(".partial")]
        assert not (mnt / "run" / "manifest.json").exists()  # not marked complete
        shutil.copytree(mnt / "run", tmp_path / "resumed")
    finally:
        subprocess.run(["umount", str(mnt)], check=False)
    r = run_cli(*args, "--out", tmp_path / "resumed", "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    for f in ("ground_truth.json", "composite.mp4", "placements.json"):
        assert (tmp_path / "resumed" / f).read_bytes() == (full / f).read_bytes(), f
    assert not (tmp_path / "resumed" / ".segments").exists()
