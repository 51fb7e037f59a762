"""Same frames, same bytes, whatever the number of cores: libx264 runs a fixed number of
threads (``video.X264_THREADS``), never its automatic count, which follows the CPUs the
process may use (issue 21). Each encode runs in a child process whose CPU affinity is
set before PyAV loads, as ``taskset -c 0`` would."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys

import pytest

from tests.helpers.cli import ROOT

ENCODE = """
import os, sys
cpus = sys.argv[2]
if cpus != "all":
    os.sched_setaffinity(0, {int(c) for c in cpus.split(",")})
import numpy as np
from rangebench.video import VideoWriter
rng = np.random.default_rng(3)
base = rng.integers(0, 256, (90, 210, 3), np.uint8).repeat(4, 0).repeat(4, 1)
with VideoWriter(sys.argv[1], 30, 640, 360, threads=int(sys.argv[3])) as w:
    for i in range(24):  # a pan over a noisy texture: every frame differs
        w.write(np.ascontiguousarray(base[:, 8 * i:8 * i + 640]))
print(len(os.sched_getaffinity(0)))
"""


def _encode(path, cpus: str, threads: int) -> tuple[str, int]:
    r = subprocess.run([sys.executable, "-c", ENCODE, str(path), cpus, str(threads)], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return hashlib.sha256(path.read_bytes()).hexdigest(), int(r.stdout.split()[-1])


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs 2 or more CPUs to compare one core with several")
def test_one_core_and_all_cores_encode_the_same_bytes(tmp_path):
    from rangebench.video import X264_THREADS

    one, n_one = _encode(tmp_path / "one.mp4", str(min(os.sched_getaffinity(0))), X264_THREADS)
    every, n_all = _encode(tmp_path / "all.mp4", "all", X264_THREADS)
    assert n_one == 1 and n_all >= 2  # the children did see 1 and several CPUs
    assert one == every
    assert (tmp_path / "one.mp4").stat().st_size > 10_000  # a real clip, not an empty container


def test_encoder_threads_must_be_fixed(tmp_path):
    from rangebench.video import VideoWriter

    with pytest.raises(ValueError, match="threads must be >= 1"):
        VideoWriter(tmp_path / "x.mp4", 30, 64, 64, threads=0)
    assert not (tmp_path / "x.mp4").exists()


PLACE = """
import os, sys
from pathlib import Path
cpus = sys.argv[2]
if cpus != "all":
    os.sched_setaffinity(0, {int(c) for c in cpus.split(",")})
root = Path(sys.argv[1])
root.mkdir(parents=True)
os.environ["RANGEBENCH_FOOTAGE"] = str(root / "footage")
from tests.helpers import golden_runs as G
G.write_scenes(root)
G.place(root, "resort")
"""


def _place(root, cpus: str) -> dict[str, str]:
    r = subprocess.run([sys.executable, "-c", PLACE, str(root), cpus], cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    videos = sorted(root.rglob("*.mp4"))
    assert {p.name for p in videos} == {"clip.mp4", "composite_0.mp4"}, videos
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in videos}


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs 2 or more CPUs to compare one core with several")
def test_render_and_place_on_one_core_give_the_bytes_of_all_cores(tmp_path):
    """The golden Resort scene rendered and placed (60 frames, 640x360) pinned to one CPU
    and on every CPU: the same footage clip.mp4 and composite bytes."""
    one = _place(tmp_path / "one", str(min(os.sched_getaffinity(0))))
    every = _place(tmp_path / "all", "all")
    assert one == every
