"""Bring your own intent classifier: ONNX files, TorchScript files and Python entry
points behind the interface of ``IntentClassifier`` (the I/O contract is written down
in ``docs/intent.md``).

A sidecar JSON next to an ONNX / TorchScript file (``model.json`` or ``model.onnx.json``)
declares::

    {"classes": ["affection", ..., "none"],   # the order of the logits
     "input": "pixels" | "normalized",         # raw pixel keypoints or rangebench's normalisation
     "window": 60,                             # observed frames (default 60)
     "forecast": true, "horizon": 30,          # whether a second output forecasts the next frames
     "name": "my-model", "trained_on": "..."}  # shown in the outputs

Inputs: keypoints (N, window, 17, 2) float32 (pixels, or normalised features) and
confidences (N, window, 17) float32 (or the 0/1 mask); missing keypoints have conf 0 and
xy 0. Outputs: logits (N, K) and, with ``forecast``, the next frames (N, horizon, 17, 2)
in the input's coordinates. Without a forecast there is no rollout, so c10 is empty.

An entry point ``package.module:factory`` is called without arguments and returns an
object with ``classes`` and ``predict(xy, conf) -> logits | (logits, forecast)`` (numpy);
optional attributes ``input``, ``window``, ``horizon``, ``name``, ``trained_on``.
"""

from __future__ import annotations

import importlib
import json
import re
import warnings
from pathlib import Path

import numpy as np

from rangebench.errors import RangebenchError, file_error
from rangebench.intent import normalize as nz

ROLLOUT_STEPS = 10
ENTRY_POINT = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")
INPUTS = ("pixels", "normalized")


def _softmax(z):
    z = z - z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


class ExternalClassifier:
    """A foreign model behind ``IntentClassifier``'s interface: ``classes``, ``window``,
    ``horizon`` (None without a forecast), ``has_forecast``, ``predict_windows``,
    ``rollout``, ``describe``."""

    def __init__(self, predict, *, classes, input: str = "pixels", window: int = 60, horizon: int | None = None,
                 kind: str, name: str, path: str, trained_on: str | None = None, meta: dict | None = None):
        if input not in INPUTS:
            raise RangebenchError(f"{path}: input must be one of {', '.join(INPUTS)}, got {input!r}")
        if not classes or not all(isinstance(c, str) for c in classes):
            raise RangebenchError(f"{path}: classes must be a non-empty list of names")
        self._predict = predict
        self.classes = tuple(classes)
        self.input = input
        self.window = int(window)
        self.horizon = None if horizon is None else int(horizon)
        self.has_forecast = self.horizon is not None and self.horizon > 0
        self.kind, self.model_name, self.path = kind, name, path
        self.meta = {"classes": list(self.classes), "window": self.window, "horizon": self.horizon, "model": name,
                     "input": input, "kind": kind, "trained_on": trained_on, **(meta or {})}

    def describe(self) -> dict:
        """What the outputs say about this classifier."""
        return {"name": self.model_name, "kind": self.kind, "path": self.path, "classes": list(self.classes),
                "includes_none": "none" in self.classes, "forecast": self.has_forecast,
                "trained_on": self.meta.get("trained_on") or "not declared", "abstain": None}

    def _call(self, xy, conf):
        """(N, W, 17, 2), (N, W, 17) in the model's input space -> logits (N, K), forecast or None."""
        out = self._predict(np.ascontiguousarray(xy, np.float32), np.ascontiguousarray(conf, np.float32))
        if isinstance(out, (tuple, list)):
            logits, fc = out[0], (out[1] if len(out) > 1 else None)
        else:
            logits, fc = out, None
        logits = np.asarray(logits, np.float64)
        if logits.shape != (len(xy), len(self.classes)):
            raise RangebenchError(f"{self.path}: the model gave logits {logits.shape}, "
                                  f"expected ({len(xy)}, {len(self.classes)}) for its {len(self.classes)} classes")
        if self.has_forecast:
            fc = None if fc is None else np.asarray(fc, np.float64)
            if fc is None or fc.shape != (len(xy), self.horizon, 17, 2):
                raise RangebenchError(f"{self.path}: declared a forecast of {self.horizon} frames, got "
                                      f"{None if fc is None else fc.shape}")
        self._check_finite(logits, "logits")
        if self.has_forecast:
            self._check_finite(fc, "forecast")
        return logits, (fc if self.has_forecast else None)

    def _check_finite(self, values: np.ndarray, what: str) -> None:
        check_finite(values, what, self.path, self.model_name)

    def _inputs(self, kpt_xy_px, kpt_conf):
        xy = np.asarray(kpt_xy_px, np.float64)
        conf = np.asarray(kpt_conf, np.float64)
        if xy.ndim != 4 or xy.shape[1:] != (self.window, 17, 2):
            raise ValueError(f"kpt_xy_px must be (n, {self.window}, 17, 2), got {xy.shape}")
        if conf.shape != xy.shape[:3]:
            raise ValueError(f"kpt_conf must be {xy.shape[:3]}, got {conf.shape}")
        if self.input == "normalized":
            return nz.normalize_keypoints(xy, conf)
        valid = (conf > 0) & np.isfinite(xy).all(axis=-1)
        return np.where(valid[..., None], xy, 0.0), np.where(valid, conf, 0.0)

    def predict_windows(self, kpt_xy_px, kpt_conf):
        """``probs`` (N, K) and the forecast in the model's coordinates (or None)."""
        a, b = self._inputs(kpt_xy_px, kpt_conf)
        logits, fc = self._call(a, b)
        return _softmax(logits), fc

    def rollout(self, kpt_xy_px, kpt_conf, steps: int = ROLLOUT_STEPS):
        """Autoregressive rollout as ``IntentClassifier.rollout``; a model without a
        forecast gives one step (the observed window) only."""
        a, b = self._inputs(kpt_xy_px, kpt_conf)
        preds, probs = [], []
        for step in range(steps if self.has_forecast else 1):
            logits, fc = self._call(a, b)
            p = _softmax(logits)
            probs.append(p)
            preds.append(p.argmax(axis=1))
            if fc is None or step == steps - 1:
                break
            a = np.concatenate([a, fc], axis=1)[:, -self.window:]
            b = np.concatenate([b, np.ones(fc.shape[:3])], axis=1)[:, -self.window:]
            if self.input == "normalized":
                a, b = nz.normalize_keypoints(a, b)
        return np.stack(preds, axis=1), np.stack(probs, axis=1)


def check_finite(values: np.ndarray, what: str, path, name: str) -> None:
    """Refuse NaN or inf outputs of an intent model: they would score every window as
    one class with full confidence (argmax of NaN is class 0, its rollout agrees: c10 1)."""
    bad = ~np.isfinite(values)
    if bad.any():
        raise RangebenchError(f"{path}: the intent model {name!r} gave non-finite {what} "
                              f"({int(bad.sum())} of {values.size} values NaN or inf); its outputs cannot be scored")


def _sidecar(path: Path) -> dict:
    for cand in (path.with_suffix(".json"), path.with_name(path.name + ".json")):
        if cand.is_file():
            try:
                d = json.loads(cand.read_text())
            except ValueError as e:
                raise file_error(cand, f"not valid JSON ({e})") from None
            if not isinstance(d, dict) or not isinstance(d.get("classes"), list):
                raise file_error(cand, 'expected an object with "classes": [...]')
            return {**d, "_path": str(cand)}
    raise file_error(path, f"no sidecar JSON ({path.with_suffix('.json').name}) declaring classes, input "
                           "(pixels|normalized) and forecast; see docs/intent.md")


def _from_sidecar(predict, path: Path, kind: str, side: dict) -> ExternalClassifier:
    fc = bool(side.get("forecast", False))
    return ExternalClassifier(predict, classes=side["classes"], input=side.get("input", "pixels"),
                              window=int(side.get("window", 60)), horizon=int(side.get("horizon", 30)) if fc else None,
                              kind=kind, name=str(side.get("name", path.stem)), path=str(path),
                              trained_on=side.get("trained_on"))


def load_onnx(path: Path) -> ExternalClassifier:
    """An ONNX intent model with its sidecar (inputs: keypoints, confidences; outputs:
    logits[, forecast])."""
    import onnxruntime as ort

    side = _sidecar(path)
    try:
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    except Exception as e:  # onnxruntime raises its own types for bad files
        raise file_error(path, f"not a loadable ONNX model ({type(e).__name__})") from None
    ins = [i.name for i in sess.get_inputs()]
    if len(ins) != 2:
        raise file_error(path, f"expected 2 inputs (keypoints, confidences), the model has {len(ins)}: {ins}")
    batch = fixed_batch(sess)

    def run(xy, conf):
        try:
            return sess.run(None, {ins[0]: xy, ins[1]: conf})
        except Exception as e:  # onnxruntime's own error types: a shape the graph does not take, ...
            raise file_error(path, f"onnxruntime could not run the model on keypoints {xy.shape}: "
                                   f"{' '.join(str(e).split())[:300]}") from None

    def predict(xy, conf):
        if batch is None or len(xy) == batch:
            return tuple(run(xy, conf))
        return _in_batches(run, xy, conf, batch)

    return _from_sidecar(predict, path, "onnx", side)


def fixed_batch(sess) -> int | None:
    """The batch size an ONNX graph was exported with (``torch.onnx.export`` without
    ``dynamic_axes`` fixes it, often at 1), or None where the batch axis is free."""
    dims = [i.shape[0] if i.shape else None for i in sess.get_inputs()]
    fixed = [d for d in dims if isinstance(d, int) and d > 0]
    return fixed[0] if fixed else None


def _in_batches(run, xy: np.ndarray, conf: np.ndarray, batch: int) -> tuple:
    """Outputs of ``run`` over ``batch`` windows at a time (the last batch padded with
    copies of the last window, their outputs dropped), concatenated."""
    outs = []
    for k in range(0, len(xy), batch):
        a, b = xy[k:k + batch], conf[k:k + batch]
        n = len(a)
        if n < batch:
            a = np.concatenate([a, np.repeat(a[-1:], batch - n, axis=0)])
            b = np.concatenate([b, np.repeat(b[-1:], batch - n, axis=0)])
        outs.append([np.asarray(o)[:n] for o in run(a, b)])
    return tuple(np.concatenate(parts) for parts in zip(*outs))


def load_torchscript(path: Path) -> ExternalClassifier:
    """A TorchScript intent model (``torch.jit.save``) with its sidecar."""
    import torch

    side = _sidecar(path)
    try:
        with warnings.catch_warnings():  # torch's deprecation notice of jit.load: the library prints nothing
            warnings.simplefilter("ignore", FutureWarning)
            mod = torch.jit.load(str(path), map_location="cpu").eval()
    except Exception as e:  # torch raises many types for bad archives
        raise file_error(path, f"not a loadable TorchScript model ({type(e).__name__})") from None

    def predict(xy, conf):
        try:
            with torch.inference_mode():
                out = mod(torch.from_numpy(xy), torch.from_numpy(conf))
        except RuntimeError as e:  # TorchScript's errors on inputs the model does not take
            raise file_error(path, f"TorchScript could not run the model on keypoints {xy.shape}: "
                                   f"{' '.join(str(e).split())[-300:]}") from None
        if isinstance(out, (tuple, list)):
            return tuple(o.numpy() for o in out)
        return out.numpy()

    return _from_sidecar(predict, path, "torchscript", side)


def load_entry_point(spec: str) -> ExternalClassifier:
    """``package.module:factory`` -> the object the factory returns, wrapped."""
    mod_name, fn_name = spec.split(":")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as e:
        raise RangebenchError(f"--intent-model {spec}: cannot import {mod_name} ({e})") from None
    factory = getattr(mod, fn_name, None)
    if not callable(factory):
        raise RangebenchError(f"--intent-model {spec}: {mod_name} has no callable {fn_name}")
    obj = factory()
    if not hasattr(obj, "predict") or not hasattr(obj, "classes"):
        raise RangebenchError(f"--intent-model {spec}: the factory must return an object with classes and predict()")
    horizon = getattr(obj, "horizon", None)
    return ExternalClassifier(obj.predict, classes=list(obj.classes), input=getattr(obj, "input", "pixels"),
                              window=int(getattr(obj, "window", 60)), horizon=horizon, kind="entry point",
                              name=str(getattr(obj, "name", spec)), path=spec,
                              trained_on=getattr(obj, "trained_on", None))


def is_torchscript(path: Path) -> bool:
    """A zip archive with TorchScript code inside (what ``torch.jit.save`` writes)."""
    import zipfile

    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as z:
        return any("/code/" in n or n.startswith("code/") for n in z.namelist())


def load_foreign(spec) -> ExternalClassifier | None:
    """An entry point, ONNX or TorchScript model named by ``spec``; None for anything else
    (a rangebench checkpoint, or the shipped default when ``spec`` is None)."""
    if spec is None:
        return None
    if isinstance(spec, str) and ENTRY_POINT.match(spec) and not Path(spec).exists():
        return load_entry_point(spec)
    p = Path(spec)
    if p.suffix.lower() == ".onnx" and p.is_file():
        return load_onnx(p)
    if p.is_file() and is_torchscript(p):
        return load_torchscript(p)
    return None
