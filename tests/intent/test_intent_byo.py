"""Bring your own intent classifier: ONNX, TorchScript and entry points, each a tiny
model built here: a "hands up" rule on pixel (or normalised) keypoints."""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest
import torch

from rangebench.errors import RangebenchError
from rangebench.intent import load_classifier, sequence_intent
from tests.helpers.intent import CLASSES, sidecar


def _hands_up_logits(xy, conf):
    """Class 0 when the wrists are above the shoulders (image y grows downwards), else class 1."""
    y = torch.where(conf > 0, xy[..., 1], xy[..., 1].mean())  # (uses conf: exporters keep the input)
    hip = y[:, :, 11:13].mean(-1)
    sh = y[:, :, 5:7].mean(-1)
    wr = y[:, :, 9:11].mean(-1)
    s = ((hip - wr) / (hip - sh + 1e-6)).mean(1) - 1.0  # > 0: wrists above the shoulders
    return torch.stack([4 * s, -4 * s], dim=1)


class HandsUp(torch.nn.Module):
    """The rule with a forecast: the last frame held for 30 frames."""

    def forward(self, xy, conf):
        return _hands_up_logits(xy, conf), xy[:, -1:].repeat(1, 30, 1, 1)


class HandsUpNoForecast(torch.nn.Module):
    def forward(self, xy, conf):
        return _hands_up_logits(xy, conf)


def _track(up: bool, T: int = 90) -> tuple[np.ndarray, np.ndarray]:
    """A standing person ~200 px tall at (1000, 500); wrists over the head or at the hips."""
    kp = np.zeros((17, 2))
    kp[:, 0] = 1000.0
    kp[0:5, 1] = 430
    kp[5:7, 1] = 470
    kp[7:9, 1] = 500 if not up else 440
    kp[9:11, 1] = 540 if not up else 400
    kp[11:13, 1] = 560
    kp[13:15, 1] = 610
    kp[15:17, 1] = 660
    kp[[1, 3, 5, 7, 9, 11, 13, 15], 0] += 20
    kp[[2, 4, 6, 8, 10, 12, 14, 16], 0] -= 20
    rng = np.random.default_rng(0)
    xy = kp[None] + rng.normal(0, 1.0, (T, 17, 2))
    return xy, np.full((T, 17), 0.9)


def _check(clf, forecast: bool):
    for up, want in ((True, "happy to see you"), (False, "none")):
        xy, conf = _track(up)
        r = sequence_intent(clf, xy, conf, np.ones(len(xy), bool))
        assert r["intent"] == want and r["n_windows"] == 4
        if forecast:  # the held last frame keeps the rollout on the same class
            assert r["c10"] == 1.0 and r["window_c10"] == [1.0] * 4
        else:
            assert r["c10"] is None and r["window_c10"] == []
    d = clf.describe()
    assert d["classes"] == CLASSES and d["includes_none"] and d["forecast"] is forecast


def test_onnx_model_with_sidecar(tmp_path):
    p = tmp_path / "hands.onnx"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(HandsUp(), (torch.zeros(2, 60, 17, 2), torch.zeros(2, 60, 17)), str(p),
                          input_names=["kpt_xy", "kpt_conf"], output_names=["logits", "forecast"],
                          dynamic_axes={k: {0: "n"} for k in ("kpt_xy", "kpt_conf", "logits", "forecast")},
                          dynamo=False)
    with pytest.raises(RangebenchError, match="no sidecar JSON"):
        load_classifier(p)
    sidecar(p)
    clf = load_classifier(p)
    assert clf.kind == "onnx" and clf.model_name == "hands-up"
    _check(clf, forecast=True)


def test_torchscript_model_without_forecast(tmp_path):
    p = tmp_path / "hands.pt"
    torch.jit.save(torch.jit.script(HandsUpNoForecast()), str(p))
    sidecar(p, forecast=False)
    clf = load_classifier(p)
    assert clf.kind == "torchscript" and not clf.has_forecast
    _check(clf, forecast=False)
    # a declared forecast the model does not give is one clear error
    sidecar(p, forecast=True)
    xy, conf = _track(True)
    with pytest.raises(RangebenchError, match="declared a forecast of 30 frames, got None"):
        sequence_intent(load_classifier(p), xy, conf, np.ones(len(xy), bool))


class _Factory:
    """What an entry point returns: normalised input (hip-centred, torso-scaled)."""

    classes = CLASSES
    input = "normalized"
    horizon = None
    name = "hands-up-normalized"

    def predict(self, feats, mask):
        y = feats[..., 1]
        s = (y[:, :, 11:13].mean(-1) - y[:, :, 9:11].mean(-1)).mean(1)  # wrists above hips: > 0
        return np.stack([s - 0.8, 0.8 - s], axis=1)


def make_hands_up():
    return _Factory()


def test_entry_point_and_bad_specs(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "byo_hands", sys.modules[__name__])
    clf = load_classifier("byo_hands:make_hands_up")
    assert clf.kind == "entry point" and clf.input == "normalized"
    _check(clf, forecast=False)
    with pytest.raises(RangebenchError, match="cannot import no_such_pkg"):
        load_classifier("no_such_pkg.mod:factory")
    with pytest.raises(RangebenchError, match="has no callable nope"):
        load_classifier("byo_hands:nope")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not onnx")
    sidecar(bad)
    with pytest.raises(RangebenchError, match="bad.onnx: not a loadable ONNX model"):
        load_classifier(bad)


def test_held_out_eval_of_a_foreign_model_reports_no_c10(tmp_path):
    from rangebench.intent.train import evaluate_classifier

    p = tmp_path / "hands.pt"
    torch.jit.save(torch.jit.script(HandsUpNoForecast()), str(p))
    sidecar(p, forecast=False, classes=["happy to see you", "laughing"])
    r = evaluate_classifier(load_classifier(p), seed=2, n_motions_per_class=2, views_per_motion=2,
                            keypoints="fk", levels={"clean": 0.0})
    assert r["n_windows"] == 8 and r["by_level"]["clean"]["c10_mean"] is None
    assert r["risk_coverage"]["by_c10"] is None and r["risk_coverage"]["by_probability"]["points"]
    # the rule sees waving arms above the shoulders and laughing hands at the belly
    assert r["per_class_recall"]["laughing"] == 1.0
