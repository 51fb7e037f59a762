"""Intent classification: normalisation, gap filling, c10, a tiny training run,
sequence_intent on literal tracks, checkpoint errors."""

from __future__ import annotations

import numpy as np
import pytest

from rangebench.errors import RangebenchError
from rangebench.intent import c10_score, fill_gaps, normalize_keypoints, sequence_intent
from rangebench.intent.normalize import normalization_transform
from rangebench.types import INTENTS
from tests.helpers.intent_synth import synth_source


def _standing(T: int = 60, x0: float = 500.0, y0: float = 300.0, torso_px: float = 40.0) -> np.ndarray:
    """A literal 2-D skeleton: hips at (x0 +- 10, y0), shoulders at (x0 +- 15, y0 - torso)."""
    xy = np.zeros((T, 17, 2))
    xy[:] = [x0, y0 - 60]  # face and everything else: somewhere above
    xy[:, 5] = [x0 + 15, y0 - torso_px]
    xy[:, 6] = [x0 - 15, y0 - torso_px]
    xy[:, 11] = [x0 + 10, y0]
    xy[:, 12] = [x0 - 10, y0]
    xy[:, 15] = [x0 + 10, y0 + 80]
    return xy


# ----------------------------------------------------------------------------- normalisation

def test_normalize_shapes_centre_scale_and_mask():
    xy = np.stack([_standing(), _standing(x0=1500, y0=900, torso_px=80)])  # (2, 60, 17, 2)
    conf = np.ones((2, 60, 17))
    conf[0, :, 0] = 0.2  # nose below the 0.5 cut in window 0
    xy[1, 7, 9] = np.nan  # a NaN keypoint is masked whatever its conf
    f, m = normalize_keypoints(xy, conf)
    assert f.shape == (2, 60, 17, 2) and m.shape == (2, 60, 17)
    assert f.dtype == np.float32 and m.dtype == np.float32
    assert m[0, :, 0].sum() == 0 and m[0, :, 1].all()
    assert m[1, 7, 9] == 0 and m[1].sum() == 60 * 17 - 1
    assert np.all(f[m == 0] == 0)
    # scale: torso diagonal = sqrt(40^2 + 30^2) = 50 px (and 100 px for the second)
    _, scale = normalization_transform(xy, conf)
    assert scale == pytest.approx([50.0, np.hypot(80, 30)])
    # hip centre -> 0; the left hip sits at +10 px / 50 px
    assert f[0, 0, 11] == pytest.approx([0.2, 0.0])
    assert f[0, 0, 15] == pytest.approx([0.2, 1.6])
    # position and size in the image do not matter: the same body twice as big elsewhere
    big = _standing(x0=2000, y0=1000, torso_px=40) * 1.0
    big = (big - [2000, 1000]) * 2 + [2000, 1000]
    f2, _ = normalize_keypoints(big[None], np.ones((1, 60, 17)))
    f1, _ = normalize_keypoints(_standing()[None], np.ones((1, 60, 17)))
    assert np.allclose(f1, f2, atol=1e-5)


def test_normalize_per_frame_centre_and_fallbacks():
    xy = _standing()
    xy += np.arange(60)[:, None, None] * np.array([4.0, 0.0])  # drifting right 4 px/frame
    conf = np.ones((60, 17))
    conf[20:30, 11:13] = 0.0  # hips lost: the centre is interpolated from frames 19 and 30
    centre, _ = normalization_transform(xy[None], conf[None])
    assert centre[0, 25] == pytest.approx([500 + 4 * 25, 300.0])
    f, m = normalize_keypoints(xy, conf)
    assert np.allclose(f[:, 15], [0.2, 1.6], atol=1e-5)  # drift removed in every frame
    # no shoulders anywhere: the scale falls back to 0.35 x the vertical extent
    c2 = np.ones((60, 17))
    c2[:, 5:7] = 0.0
    _, s2 = normalization_transform(xy[None], c2[None])
    assert s2[0] == pytest.approx(0.35 * 140.0)
    # nothing valid: zeros, empty mask, no NaN
    f3, m3 = normalize_keypoints(xy, np.zeros((60, 17)))
    assert m3.sum() == 0 and np.all(f3 == 0)


def test_fill_gaps_interpolates_short_gaps_only():
    T = 40
    xy = np.zeros((T, 17, 2))
    xy[:, :, 0] = np.arange(T)[:, None] * 2.0
    conf = np.full((T, 17), 0.9)
    present = np.ones(T, bool)
    present[5:10] = False  # 5 frames: filled
    present[20:26] = False  # 6 frames: stays masked
    present[:2] = False  # leading: stays masked
    xy[~present] = 1e6  # whatever the detector left there must not leak
    out_xy, out_c = fill_gaps(xy, conf, present)
    assert np.allclose(out_xy[5:10, 3, 0], np.arange(5, 10) * 2.0)
    assert np.all(out_c[5:10] == pytest.approx(0.9))
    assert np.all(out_c[20:26] == 0) and np.all(out_c[:2] == 0)
    assert np.isnan(out_xy[20:26]).all()
    # a single keypoint dropout inside present frames is filled too
    c = np.full((T, 17), 0.9)
    c[12:14, 9] = 0.1
    _, c2 = fill_gaps(xy, c)
    assert c2[12, 9] == pytest.approx(0.9)


# ----------------------------------------------------------------------------- c10

def test_c10_literal_sequences():
    assert c10_score([3] * 10) == 1.0
    assert c10_score([0, 1] * 5) == 0.5
    assert c10_score(list(range(10))) == pytest.approx(0.1)
    assert c10_score(["go away"] * 7 + ["come to me"] * 3) == pytest.approx(0.7)
    assert c10_score([2] * 10 + [5] * 10) == 1.0  # only the first ten count
    with pytest.raises(ValueError):
        c10_score([])


# ----------------------------------------------------------------------------- tiny training

@pytest.fixture(scope="module")
def tiny_clf():
    """A CNN-LSTM trained for a few seconds on two synthetic gestures (clean views)."""
    from rangebench.intent.classifier import IntentClassifier
    from rangebench.intent.data import DataConfig, make_windows
    from rangebench.intent.train import TrainConfig, train_model

    cfg = DataConfig(n_motions_per_class=20, views_per_motion=4, classes=INTENTS[:2], slant_range_m=(5, 40),
                     levels=(0.0,), level_probs=(1.0,), keypoint_offset_m=(0.0, 0.0))
    tr = make_windows("train", 0, cfg, source=synth_source)
    te = make_windows("test", 0, cfg, source=synth_source)
    assert not set(tr.motion_seed) & set(te.motion_seed)  # split by motion seed
    model, hist = train_model(tr.tensors(), TrainConfig(epochs=12, batch_size=16, lr=2e-3, seed=0), n_classes=2)
    clf = IntentClassifier(model, {"classes": INTENTS[:2], "window": 60, "horizon": 30, "model": "cnn_lstm"})
    return clf, te, hist


def test_tiny_training_learns_two_gestures(tiny_clf):
    from rangebench.intent.train import evaluate_windows

    clf, te, hist = tiny_clf
    assert hist[-1]["loss"] < hist[0]["loss"]
    m = evaluate_windows(clf, te)
    assert m["accuracy"] >= 0.9, m["accuracy"]
    assert len(m["running_accuracy"]) == 10 and 0.1 <= m["c10_mean"] <= 1.0
    probs, fc = clf.predict_windows(te.obs_xy[:5], te.obs_conf[:5])
    assert probs.shape == (5, 2) and np.allclose(probs.sum(1), 1, atol=1e-5)
    assert fc.shape == (5, 30, 17, 2) and np.isfinite(fc).all()


def test_sequence_intent_on_literal_tracks(tiny_clf):
    clf, te, _ = tiny_clf
    # a 120-frame track of one synthetic "pump" gesture seen from the side, 40 px torso
    kp3d = synth_source(INTENTS[1], 777, 120)
    xy = np.stack([500 + kp3d[..., 0] * 100, 400 - kp3d[..., 2] * 100], axis=-1)
    conf = np.full((120, 17), 0.9)
    present = np.ones(120, bool)
    r = sequence_intent(clf, xy, conf, present)
    assert r["n_windows"] == 7 and r["window_starts"] == [0, 10, 20, 30, 40, 50, 60]
    assert r["intent"] == INTENTS[1]
    assert 0.1 <= r["c10"] <= 1.0 and len(r["window_c10"]) == 7
    # short gaps (<= 5 frames) are interpolated: every window survives
    p2 = present.copy()
    p2[[10, 11, 12, 50, 51, 90, 91, 92, 93, 94]] = False
    r2 = sequence_intent(clf, xy, conf, p2)
    assert r2["n_windows"] == 7
    # a long hole in the middle kills the windows that are mostly hole
    p3 = present.copy()
    p3[30:90] = False
    r3 = sequence_intent(clf, xy, conf, p3)
    # windows [s, s+60) need >= 36 frames holding the person; s = 0 and 60 have 30, the rest fewer
    assert r3["n_windows"] == 0 and r3["intent"] is None and r3["c10"] is None
    r3b = sequence_intent(clf, xy, conf, p3, min_present=0.5)
    assert r3b["n_windows"] == 2 and r3b["window_starts"] == [0, 60]
    # too little data: a track shorter than one window, or never detected
    assert sequence_intent(clf, xy[:50], conf[:50], present[:50])["intent"] is None
    assert sequence_intent(clf, xy, conf, np.zeros(120, bool))["n_windows"] == 0
    with pytest.raises(ValueError):
        sequence_intent(clf, xy, conf[:, :10], present)


# ----------------------------------------------------------------------------- checkpoints

def test_checkpoint_round_trip_and_clear_errors(tiny_clf, tmp_path):
    import torch

    from rangebench.intent.classifier import load_classifier, save_checkpoint

    clf, te, _ = tiny_clf
    p = save_checkpoint(tmp_path / "tiny.pt", clf.model, classes=clf.classes,
                        hparams={"channels": 64, "kernel": 5, "hidden": 128}, training={"seed": 0})
    back = load_classifier(p)
    assert back.classes == clf.classes and back.window == 60 and back.horizon == 30
    a, _ = clf.predict_windows(te.obs_xy[:4], te.obs_conf[:4])
    b, _ = back.predict_windows(te.obs_xy[:4], te.obs_conf[:4])
    assert np.allclose(a, b, atol=1e-6)

    missing = tmp_path / "nope.pt"
    with pytest.raises(RangebenchError, match="nope.pt: intent checkpoint not found"):
        load_classifier(missing)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x00not a checkpoint" * 10)
    with pytest.raises(RangebenchError, match="junk.pt: not a readable intent checkpoint"):
        load_classifier(junk)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(RangebenchError, match="foreign.pt: not a rangebench intent checkpoint"):
        load_classifier(foreign)
    ck = torch.load(p, weights_only=True)
    ck["normalization"]["version"] = 99
    torch.save(ck, tmp_path / "oldnorm.pt")
    with pytest.raises(RangebenchError, match="normalisation version 99"):
        load_classifier(tmp_path / "oldnorm.pt")
    ck = torch.load(p, weights_only=True)
    ck["model"] = "lstm"
    torch.save(ck, tmp_path / "wrong.pt")
    with pytest.raises(RangebenchError, match="wrong.pt: weights do not fit model 'lstm'"):
        load_classifier(tmp_path / "wrong.pt")


def test_same_seed_same_weights():
    """Training is reproducible: same data and seed -> identical losses and weights."""
    import torch

    from rangebench.intent.data import DataConfig, make_windows
    from rangebench.intent.train import TrainConfig, train_model

    cfg = DataConfig(n_motions_per_class=3, views_per_motion=2, classes=INTENTS[:2])
    t = make_windows("train", 5, cfg, source=synth_source).tensors()
    t2 = make_windows("train", 5, cfg, source=synth_source).tensors()
    assert all(np.array_equal(t[k], t2[k]) for k in t)
    runs = [train_model(t, TrainConfig(model="mlp", epochs=2, seed=3), n_classes=2) for _ in range(2)]
    assert [h["loss"] for h in runs[0][1]] == [h["loss"] for h in runs[1][1]]
    for a, b in zip(runs[0][0].state_dict().values(), runs[1][0].state_dict().values()):
        assert torch.equal(a, b)
    other = train_model(t, TrainConfig(model="mlp", epochs=2, seed=4), n_classes=2)[1]
    assert other[-1]["loss"] != runs[0][1][-1]["loss"]


def test_risk_coverage_abstain_rule_and_none_rates_on_known_values():
    from rangebench.intent.train import abstain_metrics, choose_abstain_rule, none_rates, risk_coverage

    # ten windows: the five most confident are right, then two right among the rest
    score = np.array([0.99, 0.95, 0.9, 0.85, 0.8, 0.6, 0.55, 0.5, 0.45, 0.4])
    correct = np.array([1, 1, 1, 1, 1, 0, 1, 0, 1, 0], bool)
    rc = risk_coverage(correct, score, n_points=2)
    assert [p["coverage"] for p in rc["points"]] == [0.5, 1.0]
    assert [p["accuracy"] for p in rc["points"]] == [1.0, 0.7]
    assert rc["aurc"] == pytest.approx(np.mean(1 - np.cumsum(correct) / np.arange(1, 11)))
    pred, label = np.where(correct, 0, 1), np.zeros(10, int)
    c10 = np.array([1.0, 1.0, 0.9, 0.9, 1.0, 0.5, 0.9, 0.6, 0.7, 0.5])
    rule = choose_abstain_rule(pred, label, score, c10, min_coverage=0.5)
    # answering the five sure windows is all right; nothing answering fewer is allowed
    assert rule["val_accuracy_answered"] == 1.0 and rule["val_coverage"] >= 0.5
    m = abstain_metrics(pred, label, score, c10, rule, ["a", "b"])
    assert m["accuracy_answered"] == 1.0 and m["accuracy_all"] == 0.7 and m["coverage"] == rule["val_coverage"]
    classes = ["go away", "none"]
    r = none_rates(np.array([1, 1, 0, 1, 0, 0]), np.array([1, 1, 1, 0, 0, 0]), classes)
    assert r == {"none_recall": pytest.approx(2 / 3), "signalling_called_none": pytest.approx(1 / 3),
                 "n_none": 3, "n_signalling": 3}


def test_none_bias_is_the_smallest_offset_that_reaches_the_recall_within_the_budget():
    from rangebench.intent.train import choose_none_bias

    classes = ["go away", "none"]
    # four none windows (none probability 0.45, 0.4, 0.3, 0.1) and ten signalling ones
    p_none = np.array([0.45, 0.4, 0.3, 0.1] + [0.05] * 9 + [0.35])
    probs = np.stack([1 - p_none, p_none], axis=1)
    label = np.array([1] * 4 + [0] * 10)
    r = choose_none_bias(probs, label, classes, min_recall=0.75, max_signalling=0.1)
    # log-odds of the third none window: log(0.3 / 0.7) = -0.85 -> +0.9 calls it none, and the
    # signalling window at 0.35 (-0.62) too: 1 of 10 signalling called none, within budget
    assert r["none"] == pytest.approx(0.9)
    assert r["val_none_recall"] == 0.75 and r["val_signalling_called_none"] == pytest.approx(0.1)
    # a tighter budget stops before that window: the best recall without it
    r = choose_none_bias(probs, label, classes, min_recall=0.75, max_signalling=0.0)
    assert r["none"] == pytest.approx(0.5) and r["val_none_recall"] == 0.5


def test_checkpoint_logit_bias_shifts_every_prediction(tmp_path):
    import torch

    from rangebench.intent.classifier import IntentClassifier, load_classifier, save_checkpoint
    from rangebench.intent.models import build_model

    torch.manual_seed(0)
    net = build_model("mlp", n_classes=2, hparams={"hidden": 16})
    plain = save_checkpoint(tmp_path / "plain.pt", net, classes=["a", "none"], hparams={"hidden": 16})
    biased = save_checkpoint(tmp_path / "biased.pt", net, classes=["a", "none"], hparams={"hidden": 16},
                             logit_bias={"none": 2.0})
    xy = np.random.default_rng(0).uniform(100, 200, (5, 60, 17, 2))
    conf = np.ones((5, 60, 17))
    p0, _ = load_classifier(plain).predict_windows(xy, conf)
    c = load_classifier(biased)
    p1, _ = c.predict_windows(xy, conf)
    # softmax(z + b): the odds of none grow by e^2 in every window
    assert np.allclose((p1[:, 1] / p1[:, 0]) / (p0[:, 1] / p0[:, 0]), np.exp(2.0), rtol=1e-4)
    assert c.describe()["logit_bias"] == {"none": 2.0}
    with pytest.raises(RangebenchError, match="logit_bias names 'walk'"):
        IntentClassifier(net, {**c.meta, "logit_bias": {"walk": 1.0}}, "x.pt")
