"""`rangebench eval` / `rangebench view --check` end to end on a tiny real run folder:
a rendered person in an H.264 clip, literal ground truth, the real COCO yolo11n-pose."""

import csv
import json
import sys
from pathlib import Path

import pytest
from conftest import run_cli

sys.path.insert(0, str(Path(__file__).parent))
from evalscene import build_run  # noqa: E402

BINS = "0,5,10,20,30,inf"


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """Build the run once and evaluate it once (the sweep is the slow part)."""
    root = tmp_path_factory.mktemp("evalcli") / "runs"
    run = root / "tiny"
    facts = build_run(run, n_frames=6)
    r = run_cli("eval", "--run", run, "--bins", BINS, "--no-full-frame", "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    # stderr is a pipe: the sweep reports plain progress lines (6 frames: start, one per frame, end)
    assert len([ln for ln in r.stderr.splitlines() if ln.startswith("sweep ")]) == 1 + 6 + 1, r.stderr
    return root, run, facts, json.loads(r.stdout)


def _entry(result, bin_label, series):
    return next(e for e in result["bins"] if e["bin"] == bin_label and e["series"] == series)


def test_eval_detects_near_not_far(evaluated):
    _, run, facts, res = evaluated
    assert 7.5 < facts["distance_m"][1] < 8.5 and 24.5 < facts["distance_m"][2] < 26.0
    assert res["run"] == str(run) and res["stride"] == 1 and res["n_frames_evaluated"] == 6
    near, far = _entry(res, "5-10", "avatar"), _entry(res, "20-30", "cutout")
    # the 120 px person is found in every frame with most keypoints, the 27 px one never
    assert near["n_characters"] == 1 and near["detection_rate"] == 1.0
    assert near["detection_rate_ci"] == [1.0, 1.0]
    assert near["visible_keypoints"] >= 12
    assert 0.2 < near["oks_ap"] <= 1.0
    assert far["n_characters"] == 1 and far["detection_rate"] == 0.0 and far["visible_keypoints"] is None
    assert far["oks_ap"] == 0.0
    assert _entry(res, "0-5", "avatar")["n_characters"] == 0
    s = res["summary"]["series"]
    assert s["avatar"]["drop_below_range_m"] is None  # never below 0.5 within its bins
    assert s["cutout"]["drop_below_range_m"] == pytest.approx(20.0)  # first bin already below: lower edge
    assert res["detections_cached"] is False and res["tracker"] == "bytetrack"
    assert res["intent"]  # says what happened to intent (model or why not)


def test_eval_outputs_follow_the_run_folder_contract(evaluated):
    _, run, _, res = evaluated
    for name in ("detections.json", "tracks.json", "metrics.csv", "metrics.json", "figure.png", "run.rrd",
                 "eval_manifest.json"):
        assert (run / name).exists(), name
    assert not list(run.glob("*.partial")) and not list(run.glob(".*.partial"))
    dets = json.loads((run / "detections.json").read_text())
    assert len(dets) == res["n_detections"] >= 6
    d = dets[0]
    assert set(d) >= {"image_id", "category_id", "bbox", "score", "keypoints", "track_id", "provenance"}
    assert len(d["keypoints"]) == 51 and d["provenance"].startswith("tile:") and d["track_id"] >= 1
    metrics = json.loads((run / "metrics.json").read_text())
    rows = {r["character_id"]: r for r in metrics["rows"]}
    assert rows[1]["n_frames"] == 6 and rows[1]["n_matched"] == 6 and rows[2]["n_matched"] == 0
    from rangebench.detect import DetectorConfig

    assert metrics["stride"] == 1 and metrics["backend"] == DetectorConfig().backend
    # every detection is matched to the near person or unmatched; the near one's all at 5-10 m
    u = metrics["unmatched"]["overall"]
    assert u["n_detections"] == res["n_detections"] and u["n_matched"] == 6
    assert u["unmatched_per_frame"] == pytest.approx((res["n_detections"] - 6) / 6)
    assert u["precision"] == pytest.approx(6 / res["n_detections"])
    near_fp = next(b for b in metrics["unmatched"]["bins"] if b["bin"] == "5-10")
    assert near_fp["n_matched"] == 6
    assert metrics["model"].endswith("yolo11n-pose.pt")
    with open(run / "metrics.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 5 * 2  # 5 bins x 2 series
    near = next(t for t in table if t["bin"] == "5-10" and t["series"] == "avatar")
    assert float(near["detection_rate"]) == 1.0 and near["detection_rate_ci_lo"] == "1"
    assert float(near["bin_precision"]) == pytest.approx(near_fp["precision"])
    man = json.loads((run / "eval_manifest.json").read_text())
    assert man["complete"] and man["options"]["bins"] == BINS and man["git_revision"]
    assert man["detections_cache"]["key"]["stride"] == 1
    tracks = json.loads((run / "tracks.json").read_text())
    assert set(tracks["frames"]) == {str(f) for f in range(6)}


def test_run_rrd_reads_back(evaluated):
    _, run, _, _ = evaluated
    r = run_cli("view", run, "--check", "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    ents = json.loads(r.stdout)["entities"]
    assert ents["/world/camera/image/video"] == 1 + 6
    assert ents["/world/camera/image/det/boxes"] == 6
    assert ents["/world/camera/image/gt/boxes"] == 6
    assert ents["/world/camera"] == 6 and ents["/world/camera/image"] == 1
    assert ents["/metrics/frame/matched_fraction"] == 6
    assert "/world/camera/image/tiles" in ents and "/world/characters" in ents
    from rangebench.viz.recording import blueprint_view_count

    # video, 3D world, per-frame plots, 4 metrics x 2 series bar charts, summary
    assert blueprint_view_count(run / "run.rrd") == 3 + 4 * 2 + 1


def test_rebin_reuses_detections_and_latest_run_default(evaluated):
    root, run, _, first = evaluated
    r = run_cli("eval", "--bins", "10m", "--no-full-frame", "--no-rerun", "--json",
                env={"RANGEBENCH_RUNS": str(root)}, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["run"] == str(run), res["run"]
    assert res["detections_cached"] is True, r.stderr
    assert res["n_detections"] == first["n_detections"]
    assert "sweep_s" not in res["timings"]
    assert [e["bin"] for e in res["bins"] if e["series"] == "avatar"][-4:] == ["100-120", "120-150", "150-200", "200+"]
    assert _entry(res, "0-10", "avatar")["detection_rate"] == 1.0
    assert _entry(res, "20-30", "cutout")["detection_rate"] == 0.0


def test_bad_inputs_are_one_line(tmp_path):
    run = tmp_path / "broken"
    build_run(run, n_frames=2)
    (run / "ground_truth.json").write_text("{not json")
    r = run_cli("eval", "--run", run, "--json", timeout=120)
    assert r.returncode == 1 and r.stdout == ""
    assert r.stderr.strip().count("\n") == 0 and "ground_truth.json" in r.stderr and "not valid JSON" in r.stderr
    r = run_cli("view", run, "--check", timeout=120)
    assert r.returncode == 1 and "run.rrd" in r.stderr and r.stderr.strip().count("\n") == 0


def test_rebin_from_cache_gives_the_same_numbers(evaluated):
    """The first eval computes its metrics from the stored detections, so re-running from
    the cache with the same bins reproduces every value."""
    _, run, _, first = evaluated
    from rangebench.detect import TileConfig
    from rangebench.evaluate.pipeline import EvalOptions, run_eval

    again = run_eval(EvalOptions(run=run, bins=BINS, tiles=TileConfig(full_frame=False), rerun=False, progress=False))
    assert again["detections_cached"]
    from rangebench.runio import to_json

    assert json.loads(to_json(again["bins"])) == first["bins"]
    assert json.loads(to_json(again["summary"])) == first["summary"]


def test_eval_closing_lines(evaluated):
    from rangebench.commands.eval_ import closing_lines

    _, run, _, res = evaluated
    drop, kpts, files = closing_lines(res)
    for s, v in res["summary"]["series"].items():
        rng = v["drop_below_range_m"]
        assert (f"{s} at {rng:.0f} m" if rng is not None else f"{s} not within the bins") in drop
    assert files == f"figure {run / 'figure.png'}; recording {run / 'run.rrd'} (rangebench view {run})"
    # the keypoints are those of the bin holding the drop range
    fake = {"run": "/r", "outputs": ["figure.png"],
            "summary": {"series": {"avatar": {"drop_below_range_m": 54.2, "drop_below_range_ci_m": [48.0, 61.0]},
                                   "cutout": {"drop_below_range_m": None, "drop_below_range_ci_m": [None, None]}}},
            "bins": [{"series": "avatar", "bin": "40-50", "lo_m": 40.0, "hi_m": 50.0, "visible_keypoints": 9.0},
                     {"series": "avatar", "bin": "50-60", "lo_m": 50.0, "hi_m": 60.0, "visible_keypoints": 6.25}]}
    assert closing_lines(fake) == ["detection rate falls below 0.5: avatar at 54 m (95% CI 48-61 m); cutout not "
                                   "within the bins",
                                   "keypoints with conf > 0.5 there: avatar 6.2 of 17 (50-60 m bin); cutout —",
                                   "figure /r/figure.png"]


def test_compare_draws_two_evaluated_runs_labelled_by_what_produced_them(evaluated, tmp_path):
    import shutil

    from PIL import Image

    _, run, _, _ = evaluated
    a, b = tmp_path / "run_a", tmp_path / "run_b"
    for d in (a, b):
        shutil.copytree(run, d)
    # run_a at precision auto, which is what its label is about (the suite's f32 default lifted);
    # run_b at f32 (the suite's, as the cached detections of the evaluated run were made)
    for d, extra, env in ((a, (), {"RANGEBENCH_OV_PRECISION": "auto"}), (b, ("--precision", "f32"), None)):
        r = run_cli("eval", "--run", d, "--bins", BINS, "--no-full-frame", "--no-rerun", "--no-intent", *extra,
                    "--json", env=env, timeout=300)
        assert r.returncode == 0, r.stderr
    out = tmp_path / "cmp.png"
    r = run_cli("compare", a, b, "--out", out, "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    assert ma["precision"] == "auto" and not ma["detections_cached"] and mb["precision"] == "f32"
    ra, rb = res["runs"]
    assert ra["label"] == "run_a: yolo11n-pose.pt openvino auto, uniform 640/128 px @ 640"
    assert rb["label"] == "run_b: yolo11n-pose.pt openvino f32, uniform 640/128 px @ 640"
    assert res["bins"] == ["0-5", "5-10", "10-20", "20-30", "30+"]
    for cur, m in ((ra, ma), (rb, mb)):
        near = next(e for e in m["bins"] if e["bin"] == "5-10" and e["series"] == "avatar")
        assert cur["series"]["avatar"]["detection_rate"][1] == near["detection_rate"] == 1.0
        assert cur["series"]["avatar"]["visible_keypoints"][1] == pytest.approx(near["visible_keypoints"])
        assert cur["series"]["cutout"]["detection_rate"][3] == 0.0
        assert cur["series"]["cutout"]["d50_m"] == pytest.approx(20.0)
        assert cur["overall_precision"] == pytest.approx(m["unmatched"]["overall"]["precision"])
        assert cur["series"]["avatar"]["detection_rate"][0] is None  # empty bin: a gap, not a zero
    assert Image.open(out).size == (1870, 616)
    # other bins cannot share an axis: one line naming the file
    r = run_cli("eval", "--run", b, "--bins", "0,10,30", "--no-full-frame", "--no-rerun", "--no-intent",
                "--precision", "f32", timeout=300)
    assert r.returncode == 0, r.stderr
    r = run_cli("compare", a, b, "--out", tmp_path / "x.png", timeout=120)
    assert r.returncode == 1 and str(b / "metrics.json") in r.stderr and "--bins" in r.stderr
    assert r.stderr.strip().count("\n") == 0 and not (tmp_path / "x.png").exists()
