"""eval's outputs are committed together and its sweep resumes: a failure after the sweep
leaves the previous outputs byte-identical, a killed eval resumes at the next unit of
frames and gives the bytes of an undisturbed eval; the video is checked against the run
first."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from rangebench import protocols
from tests.helpers.cli import run_cli
from tests.helpers.evalscene import build_run

BINS = "0,5,10,20,30,inf"
N = 6


def _opts(run, **kw):
    from rangebench.detect import DetectorConfig, TileConfig
    from rangebench.evaluate.pipeline import EvalOptions

    base = dict(run=run, bins=BINS, tiles=TileConfig(full_frame=False), detector=DetectorConfig(backend="torch"),
                rerun=False, progress=False, intent=False)
    base.update(kw)
    return EvalOptions(**base)


def _stable(metrics_path: Path) -> dict:
    doc = json.loads(metrics_path.read_text())
    doc.pop("timings", None)
    return doc


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A run evaluated once without interruption (the bytes every other eval must give)."""
    from rangebench.evaluate.pipeline import run_eval

    root = tmp_path_factory.mktemp("evalrel")
    build_run(root / "clean", n_frames=N)
    shutil.copytree(root / "clean", root / "ref")
    run_eval(_opts(root / "ref"), protocols.get)
    return root


def _fresh(reference, tmp_path, name="run") -> Path:
    shutil.copytree(reference / "clean", tmp_path / name)
    return tmp_path / name


def test_killed_after_a_unit_resumes_with_the_same_bytes(reference, tmp_path, monkeypatch):
    """A serial eval is killed right after its first unit of frames reached the disk; the
    rerun sweeps only the other units and writes the bytes of an undisturbed eval."""
    from rangebench.detect import run_sweep as shard
    from rangebench.evaluate import pipeline

    monkeypatch.setattr(shard, "SWEEP_UNIT_FRAMES", 2)
    run = _fresh(reference, tmp_path)
    saves = []
    real_save = shard.save_detections

    def save_then_die(path, dets):
        real_save(path, dets)
        saves.append(sorted(dets))
        if len(saves) == 1:
            raise KeyboardInterrupt  # as if killed right after the first unit was written

    monkeypatch.setattr(shard, "save_detections", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        pipeline.run_eval(_opts(run), protocols.get)
    assert not (run / "metrics.json").exists() and not (run / "eval_manifest.json").exists()
    assert len(list((run / ".sweep").rglob("frames_*.npz"))) == 1
    saves.clear()
    monkeypatch.setattr(shard, "save_detections", real_save)
    swept = []
    from rangebench import detect

    real_sweep = detect.sweep_video

    def counting(detector, path, tiles, *, frames, progress, layouts=None):
        swept.extend(frames)
        yield from real_sweep(detector, path, tiles, frames=frames, progress=progress, layouts=layouts)

    monkeypatch.setattr(detect, "sweep_video", counting)
    pipeline.run_eval(_opts(run), protocols.get)
    assert swept == [2, 3, 4, 5]  # frames 0-1 (the first unit) came from its file
    ref = reference / "ref"
    assert (run / "detections.json").read_bytes() == (ref / "detections.json").read_bytes()
    assert (run / "metrics.csv").read_bytes() == (ref / "metrics.csv").read_bytes()
    assert _stable(run / "metrics.json")["bins"] == _stable(ref / "metrics.json")["bins"]
    assert not (run / ".sweep").exists() and not (run / ".eval_staging").exists()


def test_failure_after_the_sweep_leaves_previous_outputs_intact(reference, tmp_path, monkeypatch):
    from rangebench.evaluate import pipeline
    from rangebench.viz import figures

    run = tmp_path / "ref"
    shutil.copytree(reference / "ref", run)
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}

    def broken_figure(*a, **kw):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(figures, "park_figure", broken_figure)
    with pytest.raises(OSError):
        pipeline.run_eval(_opts(run, bins="0,10,inf", reuse_detections=False), protocols.get)
    after = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    assert after == before  # no new metrics.csv beside the old metrics.json, manifest unchanged
    assert json.loads((run / "eval_manifest.json").read_text())["complete"] is True


def test_a_commit_cut_short_is_finished_by_the_next_reader(reference, tmp_path, monkeypatch):
    from rangebench.runfolder import commit, load_run

    run = tmp_path / "ref"
    shutil.copytree(reference / "ref", run)
    staging = commit.new_staging(run)
    (staging / "metrics.csv").write_text("new\n")
    (staging / "eval_manifest.json").write_text('{"complete": true, "new": 1}')
    moved = []
    real_rename = commit._rename

    def die_after_first(src, dst):
        if moved:
            raise KeyboardInterrupt
        moved.append(dst)
        real_rename(src, dst)

    monkeypatch.setattr(commit, "_rename", die_after_first)
    with pytest.raises(KeyboardInterrupt):
        commit.commit(run, staging, "eval_manifest.json")
    monkeypatch.setattr(commit, "_rename", real_rename)
    man = json.loads((run / "eval_manifest.json").read_text())
    assert man["complete"] is False and man["committing"] is True  # no claim of a complete eval meanwhile
    load_run(run)  # a reader finishes the commit
    assert (run / "metrics.csv").read_text() == "new\n"
    assert json.loads((run / "eval_manifest.json").read_text()) == {"complete": True, "new": 1}
    assert not (run / ".eval_staging").exists()


def test_video_shorter_than_the_run_is_refused_before_sweeping(reference, tmp_path):
    run = _fresh(reference, tmp_path)
    man = json.loads((run / "manifest.json").read_text())
    (run / "manifest.json").write_text(json.dumps(dict(man, n_frames=2 * N)))
    r = run_cli("eval", "--run", run, "--json", timeout=120)
    assert r.returncode == 1 and r.stdout == ""
    assert r.stderr.strip() == (f"error: {run / 'composite.mp4'}: the video has {N} frames but the run has {2 * N} "
                                f"(manifest.json n_frames): the composite is cut short or from another run; rerun "
                                f"`rangebench place` or restore the video")
    assert not (run / ".sweep").exists() and not (run / "detections.json").exists()
