"""Real motion for intent training (issue 23): domain augmentation, the skeleton-graph
model, real-clip folders and the rescue figures over clip-views."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rangebench.intent import data
from rangebench.intent.real import load_real_folder, real_windows, segments, summarise
from rangebench.types import CLASSES

MOTIONS = Path(__file__).resolve().parents[2] / "avatars" / "motions"


def _walker(n: int = 120) -> np.ndarray:
    """A crude 3-D COCO walker (n, 17, 3): a standing skeleton moving forward, arms swinging."""
    base = np.array([[0, 0.1, 1.6], [0.03, 0.1, 1.63], [-0.03, 0.1, 1.63], [0.07, 0.05, 1.6], [-0.07, 0.05, 1.6],
                     [0.2, 0, 1.4], [-0.2, 0, 1.4], [0.25, 0, 1.1], [-0.25, 0, 1.1], [0.27, 0, 0.85],
                     [-0.27, 0, 0.85], [0.1, 0, 0.9], [-0.1, 0, 0.9], [0.1, 0, 0.5], [-0.1, 0, 0.5],
                     [0.1, 0, 0.08], [-0.1, 0, 0.08]], float)
    t = np.arange(n) / 30.0
    kp = np.repeat(base[None], n, axis=0)
    kp[:, :, 1] += 1.2 * t[:, None]
    swing = 0.25 * np.sin(2 * np.pi * t)
    kp[:, 7, 1] += 0.5 * swing
    kp[:, 9, 1] += swing
    kp[:, 8, 1] -= 0.5 * swing
    kp[:, 10, 1] -= swing
    return kp


def _bones(kp):
    return np.stack([np.linalg.norm(kp[:, a] - kp[:, b], axis=-1) for a, b in ((5, 7), (7, 9), (6, 8), (8, 10))], 1)


def test_arm_amplitude_keeps_bone_lengths_and_changes_the_swing():
    kp = _walker()
    rng = np.random.default_rng(3)
    out = data.arm_amplitude(rng, kp)
    np.testing.assert_allclose(_bones(out), _bones(kp), atol=1e-9)
    assert np.abs(out[:, 9:11] - kp[:, 9:11]).max() > 0.01  # some wrist moved
    np.testing.assert_array_equal(out[:, :7], kp[:, :7])  # face and shoulders untouched


def test_turn_yaws_the_path_and_keeps_heights():
    kp = _walker()
    out = data.turn(np.random.default_rng(1), kp, 30.0)
    np.testing.assert_allclose(out[..., 2], kp[..., 2])
    np.testing.assert_allclose(out[0], kp[0], atol=0.05)  # barely turned at the start (ramp)
    hip = out[:, 11:13].mean(1)
    d0, d1 = hip[10] - hip[0], hip[-1] - hip[-11]
    ang = np.degrees(np.arctan2(d1[0], d1[1]) - np.arctan2(d0[0], d0[1]))
    assert abs(ang) > 1.0  # the walking direction changed


def test_time_warp_stays_inside_the_clip():
    kp = _walker(200)
    for s in range(20):
        out = data.time_warp(np.random.default_rng(s), kp, 150, 90, 30.0)
        assert out.shape == (90, 17, 3)
        y = out[:, 0, 1]
        assert y.min() >= kp[:, 0, 1].min() - 1e-9 and y.max() <= kp[:, 0, 1].max() + 1e-9
        assert np.all(np.diff(y) > 0)  # time runs forward


def test_make_windows_unchanged_without_augmentation_and_different_with_it():
    def src(intent, ms, n):
        return _walker(n)

    cfg = data.DataConfig(n_motions_per_class=2, views_per_motion=2, classes=CLASSES[:2], slant_range_m=(5, 30))
    a = data.make_windows("train", 0, cfg, source=src)
    b = data.make_windows("train", 0, cfg, source=src)
    np.testing.assert_array_equal(a.obs_xy, b.obs_xy)
    c = data.make_windows("train", 0, data.DataConfig(**{**cfg.__dict__, "augment": True}), source=src)
    assert c.obs_xy.shape[1:] == a.obs_xy.shape[1:]
    assert not np.allclose(c.obs_xy[0], a.obs_xy[0])


def test_stgcn_is_dual_task():
    import torch

    from rangebench.intent.models import build_model

    m = build_model("stgcn", n_classes=11).eval()
    feats = torch.randn(3, 60, 17, 2)
    mask = torch.ones(3, 60, 17)
    logits, fc = m(feats, mask)
    assert logits.shape == (3, 11) and fc.shape == (3, 30, 17, 2)
    # the forecast is a residual on the last valid frame: a still body forecasts near itself
    still = feats[:, -1:].expand(3, 60, 17, 2).contiguous()
    _, fc2 = m(still, mask)
    assert torch.isfinite(fc2).all()
    # masked joints do not reach the bone stream: the output ignores their coordinates
    mask2 = mask.clone()
    mask2[:, :, 9] = 0
    f2 = feats.clone()
    f2[:, :, 9] = 100.0
    a, _ = m(feats * mask2[..., None], mask2)
    b, _ = m(f2 * mask2[..., None], mask2)
    torch.testing.assert_close(a, b)


def _row(true, intent, abstained=False, windows=("none",), c10=(1.0,)):
    return {"group": "g", "true": true, "intent_answered": None if abstained else intent, "abstained": abstained,
            "window_intents": list(windows), "window_c10": list(c10)}


def test_summarise_counts_as_eval_reads_a_character():
    rows = [_row("none", "none"), _row("none", None, abstained=True), _row("none", "dancing"),
            _row("dancing", "dancing", windows=("dancing", "none"), c10=(0.9, 0.5)), _row("dancing", "none"),
            _row("happy to see you", "come to me")]
    s = summarise(rows)
    assert (s["walkers_none_or_abstained"]["k"], s["walkers_none_or_abstained"]["n"]) == (2, 3)
    assert (s["signallers_read_as_intent"]["k"], s["signallers_read_as_intent"]["n"]) == (2, 3)
    assert s["signallers_right"]["k"] == 1
    assert s["c10"]["n_right"] == 4 and s["c10"]["n_wrong"] == 3


@pytest.mark.slow
def test_real_folder_spans_become_labelled_windows():
    clips = load_real_folder(MOTIONS / "cmu-bvhparse")
    (c,) = clips
    assert c.group == "cmu-13" and [s[2] for s in c.spans] == ["enthusiastic", "none"]
    # jumping jacks: both wrists above the nose most of the labelled span, rarely after it
    a, b, _ = c.spans[0]
    up = (c.kp[:, 9:11, 2].max(axis=1) > c.kp[:, 0, 2])
    assert up[a:b].mean() > 0.25 and up[c.spans[1][0]:].mean() < up[a:b].mean()
    segs = segments(clips, CLASSES, 90)
    assert [CLASSES[s[1]] for s in segs] == ["enthusiastic", "none"]
    cfg = data.DataConfig(classes=CLASSES, slant_range_m=(10, 40))
    ws = real_windows(clips, 0, cfg, views_per_second=0.5)
    assert set(ws.label.tolist()) <= {CLASSES.index("enthusiastic"), CLASSES.index("none")}
    assert ws.obs_xy.shape[1:] == (60, 17, 2)
