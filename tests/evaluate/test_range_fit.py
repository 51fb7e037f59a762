"""The fitted detection-vs-range curve (evaluate.range_fit) and its character-cluster
bootstrap: coverage by simulation against a known curve, the literal cases of issue 22,
and the summary fields eval writes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rangebench.binning import assign_bins, bootstrap_means, first_crossing, interval, parse_bins
from rangebench.evaluate import range_fit as rf
from rangebench.evaluate.metrics import bin_table

TRUE_D50_M = 60.0
TRUE_SLOPE = -8.0  # logit per unit log range: p 0.9 -> 0.1 between 46 and 79 m


def _draw(rng, n_chars: int, n_frames: int = 120, character_sd: float = 0.7):
    """Characters at log-uniform ranges 20-160 m whose frames share a per-character offset
    of the logit (sd 0.7): the frames of one character are correlated, as they are in a
    run. Returns distance_m, k, n (n_chars,)."""
    d = np.exp(rng.uniform(math.log(20), math.log(160), n_chars))
    logit = TRUE_SLOPE * (np.log(d) - math.log(TRUE_D50_M)) + rng.normal(0, character_sd, n_chars)
    k = rng.binomial(n_frames, 1 / (1 + np.exp(-logit)))
    return d, k.astype(float), np.full(n_chars, float(n_frames))


def _new_estimate(rng, d, k, n, n_boot):
    obs, _ = rf.observations(np.log(d), k, n)
    w, scheme = rf.cluster_weights(obs.cluster, obs.stratum, rng, n_boot)
    return rf.CurveFit.of(obs, w, scheme).ranges({"d50": 0.5}, np.exp)["d50"]


def _old_estimate(rng, d, k, n, n_boot):
    """The estimator before issue 22: bin means interpolated, characters resampled within bins."""
    edges = parse_bins("10m")
    b = assign_bins(d, edges)
    rate, nb = k / n, len(edges) - 1
    x, means, boot = np.full(nb, np.nan), np.full(nb, np.nan), np.full((n_boot, nb), np.nan)
    for i in range(nb):
        if (b == i).any():
            x[i], means[i] = d[b == i].mean(), rate[b == i].mean()
            boot[:, i] = bootstrap_means(rate[b == i], rng, n_boot)
    lower = edges[int(np.nonzero(np.isfinite(means))[0][0])]
    return interval(np.array([first_crossing(x, r, 0.5, lower) for r in boot]))


@pytest.mark.parametrize("n_chars", [8, 40])
def test_d50_interval_covers_the_true_d50(n_chars):
    """200 simulated studies of a known logistic curve. Measured (seed 1, 400 resamples):
    with 8 characters the D50 is placed in 172 of 200 studies and its interval covers 60 m
    in 97.7% of those (97.0% of all 200 counting the bracket given when it is not placed);
    with 40 characters it is placed every time and covers in 92.5%. The old estimator (bin
    means interpolated, characters resampled within bins) covers in only 16% (8
    characters) and 75.5% (40) of the same draws."""
    rng = np.random.default_rng(1)
    placed = covered = covered_or_bracketed = old_covered = 0
    for _ in range(200):
        d, k, n = _draw(rng, n_chars)
        est = _new_estimate(rng, d, k, n, 400)
        if est["value"] is not None:
            placed += 1
            hit = est["ci"][0] <= TRUE_D50_M <= est["ci"][1]
            covered += hit
            covered_or_bracketed += hit
        else:
            lo, hi = est["bracket"] or (None, None)
            covered_or_bracketed += (lo is None or lo <= TRUE_D50_M) and (hi is None or TRUE_D50_M <= hi)
        lo, hi = _old_estimate(rng, d, k, n, 400)
        old_covered += bool(np.isfinite(lo) and lo <= TRUE_D50_M <= hi)
    assert covered / placed >= 0.90
    assert covered_or_bracketed / 200 >= 0.90
    assert placed >= (190 if n_chars == 40 else 150)
    assert old_covered / 200 < 0.85  # what the docstring says of the old estimator stays true


def _literal(d, r, n_frames=100.0):
    d, r = np.asarray(d, float), np.asarray(r, float)
    return _new_estimate(np.random.default_rng(0), d, np.round(r * n_frames), np.full(len(d), n_frames), 1000)


def test_issue_cases_avatars_get_a_real_interval_real_cutouts_a_bracket():
    av = _literal([27.8, 34.5, 44.1, 60.2, 80.8, 94.4, 102.2, 131.1], [1, 1, 0.94, 0.28, 0, 0, 0, 0])
    assert 44.1 < av["value"] < 60.2
    lo, hi = av["ci"]
    assert hi - lo > 5.0 and lo < av["value"] < hi and 40.0 < lo and hi < 70.0
    real = _literal([57.1, 183.1], [0.67, 0.0])
    assert real["value"] is None and real["ci"] == [None, None]
    assert real["bracket"] == pytest.approx([57.1, 183.1])
    assert "2 characters cannot place it" in real["note"] and "between 57.1 m and 183.1 m" in real["note"]


def test_always_and_never_detected_say_where_the_data_end():
    beyond = _literal([20, 40, 80], [1.0, 0.9, 0.7])
    assert beyond["value"] is None and beyond["bracket"] == [pytest.approx(80.0), None]
    assert "out to the furthest character, at 80.0 m: beyond it" in beyond["note"]
    before = _literal([30, 60], [0.2, 0.0])
    assert before["value"] is None and before["bracket"] == [None, pytest.approx(30.0)]
    assert "already at the nearest character, at 30.0 m: before it" in before["note"]


def test_fit_recovers_a_known_curve_and_d90():
    """Noise-free rates from logit p = -8 (log d - log 60): D50 60 m, D90 60 * 9^(-1/8) = 45.4 m."""
    d = np.geomspace(20, 160, 30)
    p = 1 / (1 + np.exp(8 * (np.log(d) - math.log(60))))
    obs, _ = rf.observations(np.log(d), p * 1e4, np.full(30, 1e4))
    w, scheme = rf.cluster_weights(obs.cluster, obs.stratum, np.random.default_rng(0), 200)
    fit = rf.CurveFit.of(obs, w, scheme)
    got = fit.ranges({"d50": 0.5, "d90": 0.9}, np.exp)
    assert got["d50"]["value"] == pytest.approx(60.0, rel=1e-3)
    assert got["d90"]["value"] == pytest.approx(60 * 9 ** (-1 / 8), rel=1e-3)
    assert fit.summary()["b_per_log_unit"] == pytest.approx(-8.0, rel=1e-2)
    assert fit.summary()["deviance"] < 1.0


def test_cluster_weights_resample_whole_characters_and_strata():
    rng = np.random.default_rng(3)
    cluster = ["a", "a", "b", "c"]  # a Resort subject with two sequences moves as one
    w, scheme = rf.cluster_weights(cluster, [0, 0, 0, 0], rng, 500)
    assert (w[:, 0] == w[:, 1]).all() and w[:, 0].max() >= 2
    assert (w[:, 0] + w[:, 2] + w[:, 3] == 3).all()  # three characters drawn per resample
    assert scheme == "3 characters resampled"
    # two sequences of 5: every resample keeps 5 per sequence
    w, scheme = rf.cluster_weights(list(range(10)), [0] * 5 + [1] * 5, rng, 300)
    assert (w[:, :5].sum(1) == 5).all() and (w[:, 5:].sum(1) == 5).all()
    assert scheme == "characters resampled within each of 2 sequences"
    # two per sequence would shrink the spread: not stratified
    assert rf.cluster_weights(list(range(4)), [0, 0, 1, 1], rng, 10)[1] == "4 characters resampled"
    a = rf.cluster_weights(list(range(6)), [0] * 6, np.random.default_rng(9), 50)[0]
    b = rf.cluster_weights(list(range(6)), [0] * 6, np.random.default_rng(9), 50)[0]
    assert (a == b).all()


def test_expanded_percentiles_widen_for_few_characters():
    lo8, hi8 = rf.ci_percentiles(8)
    assert lo8 == pytest.approx(0.57, abs=0.05) and hi8 == pytest.approx(99.43, abs=0.05)
    lo_many, _ = rf.ci_percentiles(10_000)
    assert lo_many == pytest.approx(2.5, abs=0.02)


def _rows(d, r, seq=None, n_frames=60):
    return [{"sequence": (seq[i] if seq else 0), "character_id": i, "source": "avatar", "distance_m": float(di),
             "detection_rate": float(ri), "n_frames": n_frames, "n_matched": int(round(ri * n_frames)),
             "n_frames_kpts8": int(round(ri * n_frames * 0.4)), "visible_keypoints": 10.0 if ri > 0 else math.nan,
             "oks": math.nan, "intent": "dancing", "intent_pred": None, "pixel_height": 6000.0 / float(di)}
            for i, (di, ri) in enumerate(zip(d, r))]


def test_summary_fields_of_a_series():
    d = [12, 18, 25, 33, 41, 47, 55, 61, 70, 84, 95, 110]
    r = [1, 1, 1, 0.95, 0.9, 0.7, 0.45, 0.3, 0.1, 0, 0, 0]
    table, summary = bin_table(_rows(d, r), parse_bins("10m"), np.random.default_rng(0), n_boot=300)
    s = summary["series"]["avatar"]
    assert 47 < s["d50_m"] < 61 and s["d50_ci_m"][0] < s["d50_m"] < s["d50_ci_m"][1]
    assert s["d90_m"] < s["d50_m"] and s["d90_ci_m"][0] < s["d90_m"] < s["d90_ci_m"][1]
    assert s["d50_note"] is None and s["fit"]["n_characters"] == 12 and s["fit"]["n_frames"] == 720
    # keypoints: at most 40% of the frames ever give >= 8 keypoints, so that share is below 0.5 from the start
    assert s["k8_m"] is None and "already at the nearest character" in s["k8_note"]
    # pixel height = 6000 / d: the height at D50 is 6000 / D50
    assert s["h50_px"] == pytest.approx(6000.0 / s["d50_m"], rel=0.02)
    assert s["intent50_m"] is None and "no character was answered" in s["intent50_note"]
    assert isinstance(s["sequences_for_5m"], int) and s["sequences_for_5m"] >= 1
    c = s["curve"]
    assert len(c["range_m"]) == 40 and all(lo <= p <= hi for p, lo, hi in zip(c["p"], c["lo"], c["hi"]))
    assert c["p"][0] > 0.95 and c["p"][-1] < 0.05
    assert sum(e["few_characters"] for e in table) == sum(1 for e in table if 0 < e["n_characters"] < 3)


def test_sequences_for_target():
    # half-width 10 m with 8 characters in 1 sequence: 4x the characters -> 4 sequences
    assert rf.sequences_for_target([40.0, 60.0], 8, 1) == 4
    assert rf.sequences_for_target([48.0, 52.0], 8, 1) == 1  # already within +-5 m
    assert rf.sequences_for_target([None, None], 8, 1) is None


def _metrics_doc(run: str, d, r, n_boot=300):
    import json

    from rangebench.runio import to_json

    rows = _rows(d, r)
    edges = parse_bins("10m")
    table, summary = bin_table(rows, edges, np.random.default_rng(0), n_boot=n_boot)
    return json.loads(to_json({"run": run, "model": "m.pt", "bins": table, "bin_edges_m": list(map(float, edges)),
                               "summary": summary, "rows": rows}))


D12 = [12, 18, 25, 33, 41, 47, 55, 61, 70, 84, 95, 110]
R12 = [1, 1, 1, 0.95, 0.9, 0.7, 0.45, 0.3, 0.1, 0, 0, 0]


def test_compare_a_run_with_itself_and_with_a_further_seeing_one():
    from rangebench.evaluate.compare import d50_difference, difference_text

    a = _metrics_doc("/runs/a", D12, R12)
    same = d50_difference(a, a, "avatar")
    assert same["paired"] and same["diff_m"] == 0.0 and same["diff_ci_m"][0] <= 0.0 <= same["diff_ci_m"][1]
    # the same characters, each seen 15 m further out (a better model on the same placement): paired, about +15 m
    shifted = [min(1.0, r + 0.35) if d > 40 else r for d, r in zip(D12, R12)]
    b = _metrics_doc("/runs/b", D12, shifted)
    d = d50_difference(a, b, "avatar")
    assert d["paired"] and 5 < d["diff_m"] < 30 and d["diff_ci_m"][0] > 0  # the interval excludes 0
    assert difference_text(d).startswith("b - a (avatar): +") and "paired by character (12 characters)" in difference_text(d)
    # another placement (every character 1% further): unpaired, about the same difference
    c = _metrics_doc("/runs/c", [x * 1.01 for x in D12], shifted)
    u = d50_difference(a, c, "avatar")
    assert not u["paired"] and u["diff_m"] == pytest.approx(d["diff_m"] + 0.01 * b["summary"]["series"]["avatar"]["d50_m"], abs=0.5)
    assert "unpaired (different placements) (12/12 characters)" in difference_text(u)
    # a run whose D50 the data cannot place: no number, the reason
    e = _metrics_doc("/runs/e", [57.1, 183.1], [0.67, 0.0])
    n = d50_difference(a, e, "avatar")
    assert n["diff_m"] is None and "e's D50 is not placed" in n["note"]


def test_series_difference_in_one_run():
    """A second series seeing ~15 m further: its D50 minus the avatars' is positive with an
    interval; an unplaceable series gives no number and says which."""
    from rangebench.commands.eval_ import difference_lines

    far = [dict(r, source="real cutout", character_id=100 + i)
           for i, r in enumerate(_rows([x + 15 for x in D12], R12))]
    _, summary = bin_table(_rows(D12, R12) + far, parse_bins("10m"), np.random.default_rng(0), n_boot=300)
    (d,) = summary["series_differences"]
    assert (d["a"], d["b"]) == ("avatar", "real cutout") and 10 < d["d50_diff_m"] < 20
    assert d["d50_diff_ci_m"][0] < d["d50_diff_m"] < d["d50_diff_ci_m"][1] and d["d50_diff_ci_m"][0] > 0
    assert difference_lines(summary)[0].startswith("  D50 real cutout - avatar: +1")
    two = [dict(r, source="real cutout", character_id=200 + i) for i, r in enumerate(_rows([57.1, 183.1], [0.67, 0]))]
    _, summary = bin_table(_rows(D12, R12) + two, parse_bins("10m"), np.random.default_rng(0), n_boot=300)
    assert summary["series_differences"][0]["note"] == "real cutout's D50 is not placed"


def test_an_all_detected_bin_still_has_a_width():
    """11 characters all detected: resampling alone gives [1, 1]; the Wilson floor with the
    characters as trials gives 11 / (11 + 1.96^2) = 0.741 at the bottom."""
    assert rf.wilson_interval(1.0, 11) == (pytest.approx(11 / (11 + 1.959964 ** 2), abs=1e-4), 1.0)
    rows = _rows([12.0 + 0.5 * i for i in range(11)], [1.0] * 11)
    table, _ = bin_table(rows, parse_bins("10m"), np.random.default_rng(0), n_boot=200)
    e = next(e for e in table if e["bin"] == "10-20")
    assert e["detection_rate"] == 1.0 and e["detection_rate_ci"][0] == pytest.approx(0.741, abs=1e-3)
    assert e["visible_keypoints_ci"] == [10.0, 10.0]  # keypoint counts are not proportions: resampling only
