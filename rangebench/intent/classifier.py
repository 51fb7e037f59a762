"""Trained intent classifiers: checkpoints, batched prediction, autoregressive rollout, c10.

A checkpoint is a ``torch.save`` dict (loaded with ``weights_only=True``)::

    {"format": "rangebench-intent", "format_version": 1, "model": "cnn_lstm",
     "hparams": {...}, "classes": [...10 intents...], "window": 60, "horizon": 30,
     "normalization": {"version": 1, "conf_threshold": 0.5, "max_gap_frames": 5},
     "state_dict": {...}, "training": {seed, epochs, sizes, metrics}, "versions": {...},
     "abstain": {"p_min", "c10_min", ...}, "logit_bias": {"none": 1.5}}   # the last two optional

``logit_bias`` is added to the logits before the softmax, in every prediction and rollout
step (a prior shift chosen on validation data).
"""

from __future__ import annotations

import logging
from collections import Counter
from pathlib import Path
from typing import Sequence

import numpy as np

from rangebench.errors import RangebenchError
from rangebench.intent import normalize as nz

log = logging.getLogger(__name__)

FORMAT = "rangebench-intent"
FORMAT_VERSION = 1
DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "intent"
DEFAULT_CHECKPOINT = DATA_DIR / "cnn_lstm.pt"
ROLLOUT_STEPS = 10


def c10_score(predictions: Sequence) -> float:
    """Self-consistency of a rollout: the fraction of the first 10 predictions (ints or
    intent names) equal to their mode, in [0.1, 1.0] for ten predictions. Fewer than
    ten predictions are scored over what there is."""
    preds = list(predictions)[:ROLLOUT_STEPS]
    if not preds:
        raise ValueError("c10_score needs at least one prediction")
    preds = [p.item() if isinstance(p, np.generic) else p for p in preds]
    return Counter(preds).most_common(1)[0][1] / len(preds)


def abstain_mask(pmax, c10, rule: dict) -> np.ndarray:
    """(N,) bool: windows an abstain rule ``{"p_min", "c10_min"}`` does not answer (top-class
    probability under ``p_min`` or c10 under ``c10_min``; a model without a forecast passes
    c10 = 1)."""
    return (np.asarray(pmax) < float(rule.get("p_min", 0.0)) - 1e-9) | \
        (np.asarray(c10) < float(rule.get("c10_min", 0.0)) - 1e-9)


def rule_text(rule: dict) -> str:
    """An abstain rule in words, e.g. ``"top p < 0.65"`` or ``"top p < 0.55 or c10 < 0.50"``
    (a zero threshold is left out: it never abstains)."""
    parts = [f"top p < {float(rule.get('p_min', 0.0)):.2f}" if float(rule.get("p_min", 0.0)) > 0 else None,
             f"c10 < {float(rule.get('c10_min', 0.0)):.2f}" if float(rule.get("c10_min", 0.0)) > 0 else None]
    return " or ".join(p for p in parts if p) or "never (both thresholds 0)"


def logit_bias_vector(bias: dict | None, classes: Sequence[str]) -> np.ndarray:
    """(K,) float32 added to the model's logits: ``bias`` maps class names to offsets
    (a prior shift chosen on validation data, e.g. towards ``none``); absent = zeros."""
    out = np.zeros(len(classes), np.float32)
    for name, value in (bias or {}).items():
        if name not in classes:
            raise RangebenchError(f"logit_bias names {name!r}, not one of the classifier's classes")
        out[list(classes).index(name)] = float(value)
    return out


def normalization_meta() -> dict:
    return {"version": nz.NORM_VERSION, "conf_threshold": nz.CONF_THRESHOLD, "max_gap_frames": nz.MAX_GAP_FRAMES,
            "scale": "torso diagonal", "clip": nz.CLIP}


class IntentClassifier:
    """A loaded dual-task model with its metadata. ``classes`` (intent names),
    ``window`` (observed frames, 60), ``horizon`` (forecast frames, 30)."""

    def __init__(self, model, meta: dict, path: str | None = None):
        import torch

        self.model = model.eval()
        self.meta = meta
        self.path = path
        self.classes: tuple[str, ...] = tuple(meta["classes"])
        self.window: int = int(meta["window"])
        self.horizon: int = int(meta["horizon"])
        self.model_name: str = meta["model"]
        self.has_forecast = True
        self.kind = "rangebench checkpoint"
        self._torch = torch
        try:
            self.logit_bias = logit_bias_vector(meta.get("logit_bias"), self.classes)
        except RangebenchError as e:
            raise RangebenchError(f"{path or 'intent model'}: {e}") from None

    def describe(self) -> dict:
        """What the outputs say about this classifier: name, file, classes, whether they
        include ``none``, what it was trained on, its abstain rule."""
        tr = self.meta.get("training") or {}
        trained_on = tr.get("trained_on")
        if not trained_on and tr:
            d = tr.get("data") or {}
            trained_on = (f"procedural motion library only (rangebench.bodies.motions), "
                          f"{len(d.get('classes') or self.classes)} classes; no real motion")
        shipped = self.path is not None and Path(self.path).resolve() == DEFAULT_CHECKPOINT.resolve()
        path = "rangebench/data/intent/cnn_lstm.pt (shipped)" if shipped else self.path
        return {"name": self.model_name, "kind": self.kind, "path": path, "classes": list(self.classes),
                "includes_none": "none" in self.classes, "forecast": True,
                "trained_on": trained_on or "not recorded", "abstain": self.meta.get("abstain"),
                "logit_bias": self.meta.get("logit_bias"),
                "held_out_accuracy": (tr.get("held_out") or {}).get("accuracy")}

    def _forward(self, feats: np.ndarray, mask: np.ndarray, batch_size: int = 512):
        """Normalised (N, W, 17, 2) + (N, W, 17) -> logits (N, K), forecast (N, H, 17, 2)."""
        torch = self._torch
        threads = torch.get_num_threads()
        # These models are small and sequential (60 LSTM steps): one thread is faster
        # than several, and on a busy CPU several threads spin-wait (measured 0.6 s vs
        # ~0.02 s per 20-window call on a shared 2-core box). Restored afterwards so the
        # pose detector in the same process keeps its threads.
        torch.set_num_threads(1)
        try:
            return self._forward_batches(feats, mask, batch_size)
        finally:
            torch.set_num_threads(threads)

    def _forward_batches(self, feats, mask, batch_size):
        torch = self._torch
        outs_l, outs_f = [], []
        with torch.inference_mode():
            for i in range(0, len(feats), batch_size):
                lg, fc = self.model(torch.from_numpy(np.ascontiguousarray(feats[i:i + batch_size], np.float32)),
                                    torch.from_numpy(np.ascontiguousarray(mask[i:i + batch_size], np.float32)))
                outs_l.append(lg.numpy())
                outs_f.append(fc.numpy())
        if not outs_l:
            return np.zeros((0, len(self.classes)), np.float32), np.zeros((0, self.horizon, 17, 2), np.float32)
        from rangebench.intent.external import check_finite

        logits, fc = np.concatenate(outs_l) + self.logit_bias, np.concatenate(outs_f)
        check_finite(logits, "logits", self.path or "intent model", self.model_name)
        check_finite(fc, "forecast", self.path or "intent model", self.model_name)
        return logits, fc

    def _check_windows(self, kpt_xy_px, kpt_conf) -> tuple[np.ndarray, np.ndarray]:
        xy = np.asarray(kpt_xy_px, dtype=np.float64)
        conf = np.asarray(kpt_conf, dtype=np.float64)
        if xy.ndim != 4 or xy.shape[1:] != (self.window, 17, 2):
            raise ValueError(f"kpt_xy_px must be (n, {self.window}, 17, 2), got {xy.shape}")
        if conf.shape != xy.shape[:3]:
            raise ValueError(f"kpt_conf must be {xy.shape[:3]}, got {conf.shape}")
        return xy, conf

    def predict_windows(self, kpt_xy_px, kpt_conf) -> tuple[np.ndarray, np.ndarray]:
        """Classify windows of pixel keypoints.

        ``kpt_xy_px`` (N, 60, 17, 2), ``kpt_conf`` (N, 60, 17) (conf 0 / NaN xy for missed
        keypoints or frames) -> ``probs`` (N, 10) softmax over ``classes`` and
        ``forecast_px`` (N, 30, 17, 2), the next 30 frames in pixels (the forecast is
        body-relative: it is placed at the last frame's hip centre).
        """
        xy, conf = self._check_windows(kpt_xy_px, kpt_conf)
        feats, mask = nz.normalize_keypoints(xy, conf)
        centre, scale = nz.normalization_transform(xy, conf)
        logits, fc = self._forward(feats, mask)
        fc_px = fc * scale[:, None, None, None] + centre[:, -1][:, None, None, :]
        return _softmax(logits), fc_px

    def rollout_features(self, feats: np.ndarray, mask: np.ndarray, steps: int = ROLLOUT_STEPS):
        """Autoregressive rollout from normalised windows: classify, append the model's
        own forecast, keep the last ``window`` frames, re-normalise, repeat.

        Returns ``preds`` (N, steps) int class indices (step 0 = the observed window) and
        ``probs`` (N, steps, K).
        """
        feats = np.asarray(feats, np.float32)
        mask = np.asarray(mask, np.float32)
        preds, probs = [], []
        for step in range(steps):
            logits, fc = self._forward(feats, mask)
            p = _softmax(logits)
            probs.append(p)
            preds.append(p.argmax(axis=1))
            if step == steps - 1:
                break
            ones = np.ones(fc.shape[:3], np.float32)
            xy = np.concatenate([feats, fc], axis=1)[:, -self.window:]
            m = np.concatenate([mask, ones], axis=1)[:, -self.window:]
            # mask 1 -> conf 1 (valid), mask 0 -> conf 0: the same transform as for pixels
            feats, mask = nz.normalize_keypoints(xy, m)
        return np.stack(preds, axis=1), np.stack(probs, axis=1)

    def rollout(self, kpt_xy_px, kpt_conf, steps: int = ROLLOUT_STEPS):
        """``rollout_features`` on pixel windows (N, 60, 17, 2) / (N, 60, 17)."""
        xy, conf = self._check_windows(kpt_xy_px, kpt_conf)
        return self.rollout_features(*nz.normalize_keypoints(xy, conf), steps=steps)


def classifier_caption(desc: dict) -> str:
    """One line naming a classifier for figures and tables: name, classes (with or
    without ``none``), what it was trained on, whether it forecasts (c10)."""
    k = len(desc["classes"])
    tr = str(desc.get("trained_on") or "not declared")
    if tr.startswith("procedural motion library"):
        tr = "synthetic procedural motion only"
    none = "incl. 'none'" if desc.get("includes_none") else "no 'none' class"
    c10 = "" if desc.get("forecast") else "; no forecast, no c10"
    return f"{desc['name']} ({desc['kind']}): {k} classes, {none}; trained on {tr}{c10}"


def _softmax(z: np.ndarray) -> np.ndarray:
    z = z - z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


def save_checkpoint(path: str | Path, model, *, classes: Sequence[str], hparams: dict,
                    training: dict | None = None, abstain: dict | None = None,
                    logit_bias: dict | None = None) -> Path:
    """Write a checkpoint atomically (see the module docstring for the layout)."""
    import json

    import torch

    from rangebench import __version__
    from rangebench.runio import atomic_path, to_json

    # plain JSON types only: weights_only loading refuses numpy scalars
    hparams, training = json.loads(to_json(dict(hparams))), json.loads(to_json(training or {}))

    ckpt = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "model": model.name, "hparams": hparams,
        "classes": list(classes), "window": int(model.window), "horizon": int(model.horizon),
        "normalization": normalization_meta(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "training": training,
        "versions": {"rangebench": __version__, "torch": torch.__version__.split("+")[0]},
    }
    if abstain:
        ckpt["abstain"] = json.loads(to_json(abstain))
    if logit_bias:
        ckpt["logit_bias"] = {str(k): float(v) for k, v in logit_bias.items()}
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(ckpt, tmp)
    return path


def load_classifier(path: str | Path | None = None):
    """Load an intent model; ``None`` = the shipped checkpoint in ``rangebench/data/intent/``.

    Accepts rangebench checkpoints, ``.onnx`` files and TorchScript files (each with a
    sidecar JSON) and Python entry points ``package.module:factory``
    (``rangebench.intent.external``). A missing, corrupt or foreign file, or one made
    with another normalisation version, raises ``RangebenchError`` naming the file.
    """
    import torch

    from rangebench.intent import external
    from rangebench.intent.models import build_model

    foreign = external.load_foreign(path)
    if foreign is not None:
        return foreign
    p = Path(path) if path is not None else DEFAULT_CHECKPOINT
    if not p.is_file():
        hint = " (the shipped checkpoint is missing: run scripts/train_intent.py)" if path is None else ""
        raise RangebenchError(f"{p}: intent checkpoint not found{hint}")
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except Exception:  # torch raises many types for non-checkpoint bytes
        raise RangebenchError(f"{p}: not a readable intent checkpoint "
                              "(expected a file written by rangebench intent train)") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise RangebenchError(f"{p}: not a rangebench intent checkpoint (no 'format': '{FORMAT}')")
    if ckpt.get("format_version") != FORMAT_VERSION:
        raise RangebenchError(f"{p}: checkpoint format_version {ckpt.get('format_version')!r}, "
                              f"this rangebench reads {FORMAT_VERSION}")
    missing = [k for k in ("model", "hparams", "classes", "window", "horizon", "normalization", "state_dict")
               if k not in ckpt]
    if missing:
        raise RangebenchError(f"{p}: intent checkpoint lacks {', '.join(missing)}")
    norm = ckpt["normalization"]
    if not isinstance(norm, dict) or norm.get("version") != nz.NORM_VERSION:
        raise RangebenchError(f"{p}: trained with keypoint normalisation version "
                              f"{norm.get('version') if isinstance(norm, dict) else norm!r}, "
                              f"this rangebench uses {nz.NORM_VERSION}")
    try:
        model = build_model(ckpt["model"], n_classes=len(ckpt["classes"]), window=int(ckpt["window"]),
                            horizon=int(ckpt["horizon"]), hparams=ckpt["hparams"])
        model.load_state_dict(ckpt["state_dict"])
    except (ValueError, TypeError, RuntimeError, KeyError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise RangebenchError(f"{p}: weights do not fit model {ckpt.get('model')!r}: {first}") from None
    meta = {k: v for k, v in ckpt.items() if k != "state_dict"}
    log.debug("loaded intent model %s from %s", ckpt["model"], p)
    return IntentClassifier(model, meta, str(p))
