"""`rangebench eval` / `rangebench view --check` end to end on a tiny real run folder:
a rendered person in an H.264 clip, literal ground truth, the real COCO yolo11n-pose."""

import csv
import json

import pytest

from rangebench import protocols
from tests.helpers.cli import run_cli
from tests.helpers.evalscene import build_run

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
    assert near["detection_rate_ci"] == [None, None] and near["few_characters"] is True  # one character: no interval
    assert near["visible_keypoints"] >= 12
    assert 0.2 < near["oks_ap"] <= 1.0
    assert far["n_characters"] == 1 and far["detection_rate"] == 0.0 and far["visible_keypoints"] is None
    assert far["oks_ap"] == 0.0
    assert _entry(res, "0-5", "avatar")["n_characters"] == 0
    s = res["summary"]["series"]
    # one character each: the data bracket the D50 on one side only
    assert s["avatar"]["d50_m"] is None and s["avatar"]["d50_bracket_m"][1] is None
    assert s["avatar"]["d50_bracket_m"][0] == pytest.approx(facts["distance_m"][1], abs=0.5)
    assert s["cutout"]["d50_m"] is None and s["cutout"]["d50_bracket_m"][0] is None
    assert "before it" in s["cutout"]["d50_note"]
    assert s["cutout"]["drop_below_range_m"] == pytest.approx(20.0)  # deprecated field: first bin's lower edge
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
    assert float(near["detection_rate"]) == 1.0 and near["detection_rate_ci_lo"] == ""  # one character: no interval
    assert near["few_characters"] == "True"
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

    again = run_eval(EvalOptions(run=run, bins=BINS, tiles=TileConfig(full_frame=False), rerun=False, progress=False), protocols.get)
    assert again["detections_cached"]
    from rangebench.runio import to_json

    assert json.loads(to_json(again["bins"])) == first["bins"]
    assert json.loads(to_json(again["summary"])) == first["summary"]


def test_eval_closing_lines(evaluated):
    from rangebench.commands.eval_ import closing_lines

    _, run, _, res = evaluated
    drop, kpts, files = closing_lines(res)
    assert drop.startswith("detection rate falls below 0.5: avatar not placed (beyond ")
    assert "cutout not placed (before " in drop
    assert files == f"figure {run / 'figure.png'}; recording {run / 'run.rrd'} (rangebench view {run})"
    # the keypoints are those of the bin holding the D50
    fake = {"run": "/r", "outputs": ["figure.png"],
            "summary": {"series": {"avatar": {"d50_m": 54.2, "d50_ci_m": [48.0, 61.0], "fit": {"n_characters": 8}},
                                   "cutout": {"d50_m": None, "d50_ci_m": [None, None],
                                              "d50_bracket_m": [57.1, 183.1]}}},
            "bins": [{"series": "avatar", "bin": "40-50", "lo_m": 40.0, "hi_m": 50.0, "visible_keypoints": 9.0},
                     {"series": "avatar", "bin": "50-60", "lo_m": 50.0, "hi_m": 60.0, "visible_keypoints": 6.25}]}
    assert closing_lines(fake) == ["detection rate falls below 0.5: avatar D50 54 m [48, 61] (8 characters); "
                                   "cutout not placed (between 57 and 183 m)",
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
        assert cur["series"]["cutout"]["d50_m"] is None  # one character, missed: the data cannot place it
        assert "before it" in cur["series"]["cutout"]["d50_note"]
        assert cur["overall_precision"] == pytest.approx(m["unmatched"]["overall"]["precision"])
        assert cur["series"]["avatar"]["detection_rate"][0] is None  # empty bin: a gap, not a zero
    assert Image.open(out).size == (1870, 616)
    # copies of one placement are paired by character; with one character per series no D50 is placed, so no difference
    assert [(d["series"], d["paired"], d["diff_m"]) for d in res["d50_differences"]] == \
        [("avatar", True, None), ("cutout", True, None)]
    assert "D50 difference run_b - run_a (avatar): not placed: run_a's D50 is not placed" in \
        run_cli("compare", a, b, "--out", tmp_path / "cmp2.png", timeout=120).stdout.replace("\n", " ")
    # other bins cannot share an axis: one line naming the file
    r = run_cli("eval", "--run", b, "--bins", "0,10,30", "--no-full-frame", "--no-rerun", "--no-intent",
                "--precision", "f32", timeout=300)
    assert r.returncode == 0, r.stderr
    r = run_cli("compare", a, b, "--out", tmp_path / "x.png", timeout=120)
    assert r.returncode == 1 and str(b / "metrics.json") in r.stderr and "--bins" in r.stderr
    assert r.stderr.strip().count("\n") == 0 and not (tmp_path / "x.png").exists()


def test_terminal_tables_fit_80_columns_and_print_intervals():
    import io

    from rich.console import Console

    from rangebench.commands.eval_ import bin_tables, range_lines

    def entry(lab, lo, n, series):
        few = n < 3
        return {"bin": lab, "lo_m": lo, "hi_m": lo + 10, "series": series, "n_characters": n, "few_characters": few,
                "detection_rate": 0.9412, "detection_rate_ci": [None, None] if few else [0.8823, 0.9934],
                "visible_keypoints": 12.34, "visible_keypoints_ci": [None, None] if few else [10.12, 14.56],
                "oks_ap": 0.5123, "n_intent": 3, "n_intent_abstained": 1, "intent_accuracy": 0.6667}
    bins = [entry("100-120", 100, 5, "rendered cutout"), entry("120-150", 120, 2, "rendered cutout")]
    console = Console(width=80, file=io.StringIO(), record=True)
    for t in bin_tables(bins):
        console.print(t)
    text = console.export_text()
    assert max(len(line) for line in text.splitlines()) <= 80 and "…" not in text
    assert "0.94 [0.88, 0.99]" in text and "12.3 [10.1, 14.6]" in text and "0.67 (3/4)" in text
    assert " 2* " in text and "; * fewer than 3 characters: no interval" in text
    s = {"avatar": {"d50_m": 55.2, "d50_ci_m": [46.1, 61.3], "d90_m": 47.0, "d90_ci_m": [41.0, 53.0],
                    "fit": {"n_characters": 8}, "k8_m": None, "k8_note": "the share ... before it",
                    "h50_px": 98.4, "h50_ci_px": [91.0, 104.0], "sequences_for_5m": 5},
         "real cutout": {"d50_m": None, "d50_note": "2 characters cannot place it: ...", "d90_m": None,
                         "d90_note": "the detection rate is below 0.9 already ...", "fit": {"n_characters": 2}}}
    lines = range_lines(s)
    assert "  avatar: D50 55 m [46, 61] (8 characters); D90 47 m [41, 53] (8 characters)" in lines
    assert "  avatar: 8 characters give +-8 m; about 5 sequences in all would give +-5 m (half-width taken as " \
           "1/sqrt(characters))" in lines
    assert any(line.startswith("  avatar: detection 0.5 at a person height of 98 px [91, 104]") for line in lines)
    assert "  real cutout: D50 not placed: 2 characters cannot place it: ...; D90 not placed: the detection rate " \
           "is below 0.9 already ..." in lines
    s["real cutout"]["d50_bracket_m"] = [57.1, 183.1]
    assert "  real cutout: more characters between 57 and 183 m would place its D50: rangebench study, or place " \
           "--range-m 46,220" in range_lines(s)


def test_a_shipped_model_runs_at_its_own_threshold_unless_told(evaluated, tmp_path):
    """``--model far`` without ``--conf`` runs at the threshold its training record states
    (chosen on validation data), and metrics.json says so; ``--conf`` still wins."""
    import shutil

    from rangebench.detect.backend import DEFAULT_CONF, DetectorConfig, operating_conf
    from rangebench.evaluate.compare import run_label

    _, run, _, _ = evaluated
    assert operating_conf(None) == DEFAULT_CONF == 0.25 and operating_conf("far") != DEFAULT_CONF
    assert DetectorConfig().conf == 0.25 and DetectorConfig(model="far").conf == operating_conf("far")  # the API too
    assert DetectorConfig(model="far", conf=0.3).conf == 0.3
    for extra, conf in (((), operating_conf("far")), (("--conf", "0.3"), 0.3)):
        d = tmp_path / f"run_{conf}"
        shutil.copytree(run, d)
        r = run_cli("eval", "--run", d, "--bins", BINS, "--no-full-frame", "--no-rerun", "--no-intent", "--model",
                    "far", "--backend", "torch", *extra, "--json", timeout=300)
        assert r.returncode == 0, r.stderr
        m = json.loads((d / "metrics.json").read_text())
        assert m["conf"] == conf and m["model"].endswith("far-pose.pt")
        assert f"far-pose.pt torch f32 conf {conf:g}, uniform" in run_label(m)  # compare's legend says it
        assert f"conf {conf:g})" in run_cli("eval", "--run", d, "--bins", BINS, "--no-full-frame", "--no-rerun",
                                            "--no-intent", "--model", "far", "--backend", "torch", *extra,
                                            timeout=300).stdout  # cached: the terminal header says it
