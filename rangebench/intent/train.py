"""Training and held-out evaluation of the dual-task intent models.

Loss (the paper): 1.0 x keypoint L2 + 0.3 x cross-entropy, Adam. The L2 term is the
mean squared error per forecast coordinate in normalised units (torso lengths) over
the valid future keypoints; a per-window *sum* over 30 x 17 x 2 coordinates would
drown the classification term.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from rangebench.intent.classifier import ROLLOUT_STEPS, IntentClassifier, abstain_mask, c10_score

log = logging.getLogger(__name__)

LAMBDA_KP = 1.0
LAMBDA_CLS = 0.3
C10_THRESHOLDS = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)


@dataclass(frozen=True)
class TrainConfig:
    model: str = "cnn_lstm"
    epochs: int = 12
    batch_size: int = 32
    lr: float = 1e-3
    seed: int = 0
    threads: int = 1  # 2 threads on an idle 2-core box: ~1.4x faster; on a shared one 5-10x slower than 1

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def seed_everything(seed: int, threads: int = 2) -> None:
    """Seeds and deterministic kernels so the same seed gives the same weights."""
    import torch

    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True, warn_only=True)


def train_model(tensors: dict[str, np.ndarray], cfg: TrainConfig, *, n_classes: int = 10, window: int = 60,
                horizon: int = 30, hparams: dict | None = None,
                on_epoch: Callable[[int, dict], None] | None = None, init_state: dict | None = None):
    """Train one model on ``WindowSet.tensors()`` output, from ``init_state`` (a state dict:
    fine-tuning) or from scratch. Returns (model, history list)."""
    import torch
    from torch import nn

    from rangebench.intent.models import build_model

    seed_everything(cfg.seed, cfg.threads)
    model = build_model(cfg.model, n_classes=n_classes, window=window, horizon=horizon, hparams=hparams)
    if init_state is not None:
        model.load_state_dict(init_state)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    # gentle decay: a few CPU epochs do not need more schedule than this
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(cfg.epochs, 1), eta_min=cfg.lr * 0.05)
    t = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in tensors.items()}
    n = len(t["label"])
    gen = torch.Generator().manual_seed(cfg.seed)
    ce = nn.CrossEntropyLoss()
    history = []
    for epoch in range(cfg.epochs):
        model.train()
        t0 = time.perf_counter()
        perm = torch.randperm(n, generator=gen)
        sums = np.zeros(3)
        correct = 0
        for i in range(0, n, cfg.batch_size):
            b = perm[i:i + cfg.batch_size]
            logits, fc = model(t["feats"][b], t["mask"][b])
            tm = t["target_mask"][b]
            kp = (((fc - t["target"][b]) ** 2).sum(-1) * tm).sum() / (2 * tm.sum()).clamp(min=1)
            cl = ce(logits, t["label"][b])
            loss = LAMBDA_KP * kp + LAMBDA_CLS * cl
            opt.zero_grad()
            loss.backward()
            opt.step()
            sums += np.array([loss.item(), kp.item(), cl.item()]) * len(b)
            correct += int((logits.argmax(1) == t["label"][b]).sum())
        sched.step()
        row = {"epoch": epoch + 1, "loss": sums[0] / n, "kp_l2": sums[1] / n, "ce": sums[2] / n,
               "train_accuracy": correct / n, "seconds": time.perf_counter() - t0}
        history.append(row)
        log.info("epoch %d: loss %.4f kp %.4f ce %.4f acc %.3f", row["epoch"], row["loss"], row["kp_l2"], row["ce"],
                 row["train_accuracy"])
        if on_epoch:
            on_epoch(epoch + 1, row)
    model.eval()
    return model, history


def confusion_matrix(y_true, y_pred, n_classes: int) -> np.ndarray:
    """(K, K) counts, rows = true class, columns = predicted."""
    cm = np.zeros((n_classes, n_classes), np.int64)
    np.add.at(cm, (np.asarray(y_true, int), np.asarray(y_pred, int)), 1)
    return cm


def classification_metrics(y_true, y_pred, classes) -> dict:
    """accuracy, macro_f1, per-class recall and the confusion matrix."""
    k = len(classes)
    cm = confusion_matrix(y_true, y_pred, k)
    tp = np.diag(cm).astype(float)
    support, predicted = cm.sum(1), cm.sum(0)
    with np.errstate(invalid="ignore", divide="ignore"):
        recall = np.where(support > 0, tp / support, np.nan)
        precision = np.where(predicted > 0, tp / predicted, 0.0)
        f1 = np.where(precision + np.nan_to_num(recall) > 0,
                      2 * precision * np.nan_to_num(recall) / (precision + np.nan_to_num(recall)), 0.0)
    present = support > 0
    n = int(cm.sum())
    return {"n": n, "accuracy": float(tp.sum() / n) if n else float("nan"),
            "macro_f1": float(f1[present].mean()) if present.any() else float("nan"),
            "per_class_recall": {c: (float(r) if np.isfinite(r) else None) for c, r in zip(classes, recall)},
            "confusion": cm.tolist()}


def rollout_metrics(preds: np.ndarray, y_true: np.ndarray, n_classes: int) -> dict:
    """Running accuracy along the rollout and c10 selective prediction.

    ``preds`` (N, 10) class indices of the rollout, ``y_true`` (N,). Running accuracy
    Acc_l = mean over the first l steps, averaged within each class then across classes
    (the paper's Figure 3). Selective prediction acts on the first prediction (the one
    a system would use) when c10 >= threshold; ``c10_bins`` sorts windows by c10 into
    five equal bins and gives the accuracy of the rollout's majority vote in each.
    """
    y = np.asarray(y_true, int)
    hit = preds == y[:, None]
    run = np.cumsum(hit, axis=1) / np.arange(1, preds.shape[1] + 1)
    classes = [c for c in range(n_classes) if (y == c).any()]
    running = np.mean([run[y == c].mean(axis=0) for c in classes], axis=0)
    c10 = np.array([c10_score(r) for r in preds])
    mode = np.array([np.bincount(r, minlength=n_classes).argmax() for r in preds])
    sel = {}
    for th in C10_THRESHOLDS:
        keep = c10 >= th - 1e-9
        sel[f"{th:.1f}"] = {"coverage": float(keep.mean()),
                            "accuracy": float(hit[keep, 0].mean()) if keep.any() else None}
    order = np.argsort(c10, kind="stable")
    bins = [{"c10_min": float(c10[b].min()), "c10_max": float(c10[b].max()),
             "majority_vote_accuracy": float((mode[b] == y[b]).mean()), "n": int(len(b))}
            for b in np.array_split(order, 5) if len(b)]
    return {"running_accuracy": running.tolist(), "c10_mean": float(c10.mean()), "selective": sel, "c10_bins": bins}


def evaluate_windows(clf, ws) -> dict:
    """Held-out metrics of a classifier on a ``WindowSet``: classification metrics of
    the observed window's prediction, rollout metrics (None for a classifier without a
    forecast), forecast error (normalised units; rangebench checkpoints only) and the
    raw predictions (``_pred`` (N,), ``_c10`` (N,) (NaN without a forecast), ``_pmax``
    (N,) top-class probability)."""
    preds, probs = clf.rollout(ws.obs_xy, ws.obs_conf, steps=ROLLOUT_STEPS)
    probs0 = probs[:, 0]
    out = classification_metrics(ws.label, preds[:, 0], clf.classes)
    forecast = getattr(clf, "has_forecast", True)
    if forecast:
        out.update(rollout_metrics(preds, ws.label, len(clf.classes)))
    else:
        out.update({"running_accuracy": None, "c10_mean": None, "selective": None, "c10_bins": None,
                    "c10_note": "no forecast: no rollout, no c10"})
    out["forecast_mse"] = None
    if isinstance(clf, IntentClassifier):
        t = ws.tensors()
        _, fc = clf._forward(t["feats"], t["mask"])
        tm = t["target_mask"]
        out["forecast_mse"] = float((((fc - t["target"]) ** 2).sum(-1) * tm).sum() / (2 * max(tm.sum(), 1)))
    out["_pred"] = preds[:, 0]
    out["_c10"] = np.array([c10_score(r) for r in preds]) if forecast else np.full(len(preds), np.nan)
    out["_pmax"] = probs0.max(axis=1)
    out["_probs"] = probs0
    return out


HEIGHT_BINS_PX = (0, 40, 80, 160, 320, 100_000)


def accuracy_by_height(ws, pred: np.ndarray) -> list[dict]:
    """Accuracy per person-pixel-height bin (``HEIGHT_BINS_PX``)."""
    rows = []
    h = ws.person_height_px
    for lo, hi in zip(HEIGHT_BINS_PX[:-1], HEIGHT_BINS_PX[1:]):
        sel = (h >= lo) & (h < hi)
        rows.append({"height_px": [lo, hi if hi < 100_000 else None], "n": int(sel.sum()),
                     "accuracy": float((pred[sel] == ws.label[sel]).mean()) if sel.any() else None})
    return rows


def save_confusion_png(path, cm, classes, title: str = "") -> None:
    """Row-normalised confusion matrix as a PNG (atomic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rangebench.runio import atomic_path

    cm = np.asarray(cm, float)
    norm = cm / np.maximum(cm.sum(1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(7.5, 6.5), dpi=110)
    im = ax.imshow(norm, vmin=0, vmax=1, cmap="Blues")
    ax.set_xticks(range(len(classes)), classes, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(classes)), classes, fontsize=8)
    for i in range(len(classes)):
        for j in range(len(classes)):
            if cm[i, j]:
                ax.text(j, i, f"{norm[i, j]:.2f}", ha="center", va="center", fontsize=6,
                        color="white" if norm[i, j] > 0.5 else "black")
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.046)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


# ----------------------------------------------------------------------------- recipes

EVAL_LEVELS = {"clean": 0.0, "mild": 0.5, "detector": 1.0, "heavy": 2.0}


def cached_source(source=None, keypoints: str = "fk", variety: bool = False):
    """Memoise a keypoint source so several corruption levels reuse the same motions."""
    from functools import lru_cache

    from rangebench.intent.data import KEYPOINT_SOURCES, with_variety

    if source is None and keypoints not in KEYPOINT_SOURCES:
        raise ValueError(f"keypoints must be one of {', '.join(KEYPOINT_SOURCES)}, got {keypoints!r}")
    if source is None:
        source = with_variety(KEYPOINT_SOURCES[keypoints]) if variety else KEYPOINT_SOURCES[keypoints]
    return lru_cache(maxsize=None)(source)


def evaluate_classifier(clf: IntentClassifier, *, seed: int = 1, n_motions_per_class: int = 20,
                        views_per_motion: int = 3, source=None, keypoints: str = "mixed",
                        levels: dict[str, float] | None = None, variety: bool | None = None,
                        on_progress: Callable[[str, int, int], None] | None = None) -> dict:
    """Held-out evaluation on synthetic windows from test-split motion seeds.

    One window set per corruption level (same motions and cameras, different
    corruption). Top-level ``accuracy``/``macro_f1``/``per_class_recall``/``confusion``
    are on clean windows; ``by_level`` holds each level's metrics; ``by_height_px`` the
    detector-level accuracy per person pixel height; ``rollout`` the running accuracy
    and c10 selective prediction at the detector level. ``keypoints`` picks the 3-D
    keypoint definition (``data.KEYPOINT_SOURCES``: fk, anny, mixed). ``variety`` (the
    motion library's wider ``variety=True`` motions; default: as the classifier was
    trained). ``risk_coverage`` (detector level) ranks windows by top-class probability
    and by c10; ``abstain`` applies the classifier's abstain rule when it has one.
    """
    from rangebench.intent.data import DataConfig, make_windows

    levels = levels or EVAL_LEVELS
    if variety is None:
        variety = bool(((clf.meta.get("training") or {}).get("data") or {}).get("variety", False))
    src = cached_source(source, keypoints, variety)
    cfg = DataConfig(n_motions_per_class=n_motions_per_class, views_per_motion=views_per_motion,
                     classes=tuple(clf.classes), variety=variety)
    by_level, sets = {}, {}
    for name, lv in levels.items():
        ws = make_windows("test", seed, cfg, source=src, level=lv,
                          on_progress=(lambda d, t, name=name: on_progress(name, d, t)) if on_progress else None)
        m = evaluate_windows(clf, ws)
        sets[name] = (ws, m)
        by_level[name] = {k: v for k, v in m.items() if not k.startswith("_")}
    first = next(iter(levels))
    ref = "detector" if "detector" in levels else first
    top = by_level[first]
    out = {"seed": seed, "split": "test", "keypoints": keypoints if source is None else "custom",
           "n_windows": top["n"], "accuracy": top["accuracy"],
           "macro_f1": top["macro_f1"], "per_class_recall": top["per_class_recall"], "confusion": top["confusion"],
           "classes": list(clf.classes), "levels": dict(levels),
           "by_level": {k: {kk: v[kk] for kk in ("n", "accuracy", "macro_f1", "c10_mean", "forecast_mse")}
                        for k, v in by_level.items()},
           "by_height_px": accuracy_by_height(sets[ref][0], sets[ref][1]["_pred"]),
           "rollout": {"level": ref, **{k: by_level[ref][k] for k in ("running_accuracy", "c10_mean", "selective",
                                                                      "c10_bins")}},
           "confusion_by_level": {k: v["confusion"] for k, v in by_level.items()}, "variety": variety}
    ref_ws, ref_m = sets[ref]
    correct = ref_m["_pred"] == ref_ws.label
    out["risk_coverage"] = {"level": ref, "by_probability": risk_coverage(correct, ref_m["_pmax"]),
                            "by_c10": (risk_coverage(correct, ref_m["_c10"])
                                       if np.isfinite(ref_m["_c10"]).all() else None)}
    rule = clf.meta.get("abstain")
    if rule:
        out["abstain"] = {lv: abstain_metrics(m["_pred"], ws.label, m["_pmax"], m["_c10"], rule, clf.classes)
                          for lv, (ws, m) in sets.items()}
        out["abstain"]["rule"] = rule
    if "none" in clf.classes:
        out["none_rates"] = {lv: none_rates(m["_pred"], ws.label, clf.classes) for lv, (ws, m) in sets.items()}
    return out


def risk_coverage(correct: np.ndarray, score: np.ndarray, n_points: int = 10) -> dict:
    """Selective prediction: keep the windows with the highest ``score`` (N,); accuracy
    and risk (1 - accuracy) at coverages 0.1 .. 1.0, and the area under the risk-coverage
    curve (AURC, lower is better; ties in the score are kept together)."""
    correct = np.asarray(correct, bool)
    score = np.asarray(score, float)
    n = len(correct)
    if n == 0:
        return {"points": [], "aurc": None}
    order = np.argsort(-score, kind="stable")
    cum = np.cumsum(correct[order]) / np.arange(1, n + 1)
    pts = []
    for cov in np.linspace(1.0 / n_points, 1.0, n_points):
        k = max(int(round(cov * n)), 1)
        thr = score[order][k - 1]
        keep = score >= thr  # the whole tie group at the cut
        pts.append({"coverage": float(keep.mean()), "threshold": float(thr),
                    "accuracy": float(correct[keep].mean()), "risk": float(1 - correct[keep].mean())})
    return {"points": pts, "aurc": float(np.mean(1 - cum))}


def abstain_metrics(pred, label, pmax, c10, rule: dict, classes) -> dict:
    """Coverage and accuracy on the windows an abstain rule answers."""
    ab = abstain_mask(pmax, c10, rule)
    keep = ~ab
    hit = np.asarray(pred) == np.asarray(label)
    return {"coverage": float(keep.mean()), "accuracy_answered": float(hit[keep].mean()) if keep.any() else None,
            "accuracy_all": float(hit.mean()), "n": int(len(hit))}


def choose_abstain_rule(pred, label, pmax, c10, *, min_coverage: float = 0.7) -> dict:
    """The (p_min, c10_min) pair with the best accuracy on the answered windows among
    those that answer at least ``min_coverage`` of them (validation data)."""
    best = None
    hit = np.asarray(pred) == np.asarray(label)
    for p_min in np.round(np.arange(0.0, 0.96, 0.05), 2):
        for c_min in (0.0, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0):
            keep = ~abstain_mask(pmax, c10, {"p_min": p_min, "c10_min": c_min})
            if keep.mean() < min_coverage:
                continue
            acc = float(hit[keep].mean())
            if best is None or acc > best["val_accuracy_answered"] + 1e-12:
                best = {"p_min": float(p_min), "c10_min": float(c_min), "val_accuracy_answered": acc,
                        "val_coverage": float(keep.mean()), "val_accuracy_all": float(hit.mean())}
    return {**best, "min_coverage": min_coverage}


NONE_BIAS_GRID = tuple(np.round(np.arange(0.0, 4.01, 0.1), 2))


def choose_none_bias(probs, label, classes, *, min_recall: float = 0.9, max_signalling: float = 0.10,
                     grid=NONE_BIAS_GRID) -> dict:
    """The logit offset for ``none`` (a prior shift) chosen on validation windows: the
    smallest in ``grid`` (ascending; default ``NONE_BIAS_GRID``) whose ``none`` recall reaches
    ``min_recall`` while at most ``max_signalling`` of the signalling windows are called
    ``none``; when no offset does both, the one with the best recall within
    ``max_signalling`` (the smallest offset when none keeps within it)."""
    k = list(classes).index("none")
    logp = np.log(np.clip(np.asarray(probs, float), 1e-12, None))
    label = np.asarray(label)
    best = None
    for b in grid:
        z = logp.copy()
        z[:, k] += b
        pred = z.argmax(1)
        r = none_rates(pred, label, classes)
        row = {"none": float(b), "val_none_recall": r["none_recall"],
               "val_signalling_called_none": r["signalling_called_none"],
               "val_accuracy": float((pred == label).mean())}
        if r["signalling_called_none"] > max_signalling + 1e-12:
            best = best or {**row, "over_max_signalling": True}
            break  # the share only grows with the offset
        if best is None or r["none_recall"] > best["val_none_recall"] + 1e-12:
            best = row
        if r["none_recall"] >= min_recall - 1e-12:
            break
    return {**best, "min_recall": min_recall, "max_signalling": max_signalling}


def none_rates(pred, label, classes) -> dict:
    """``none`` recall and the share of signalling windows called ``none``."""
    k = list(classes).index("none")
    pred, label = np.asarray(pred), np.asarray(label)
    is_none = label == k
    return {"none_recall": float((pred[is_none] == k).mean()) if is_none.any() else None,
            "signalling_called_none": float((pred[~is_none] == k).mean()) if (~is_none).any() else None,
            "n_none": int(is_none.sum()), "n_signalling": int((~is_none).sum())}


def train_recipe(model: str = "cnn_lstm", *, epochs: int = 12, seed: int = 0, n_motions_per_class: int = 60,
                 views_per_motion: int = 6, lr: float = 2e-3, batch_size: int = 32, hparams: dict | None = None,
                 keypoints: str = "mixed", source=None, classes: tuple[str, ...] | None = None,
                 variety: bool = False, definition_jitter: bool = False, none_view_factor: int = 1,
                 threads: int = 1, on_data=None, on_epoch=None):
    """Build the training set (train-split motion seeds of ``seed``) and train one model.

    ``classes`` default: the ten intents. Returns (model, info) with ``info`` = the
    training metadata stored in checkpoints.
    """
    from rangebench.intent.data import DataConfig, make_windows
    from rangebench.intent.models import DEFAULT_HPARAMS
    from rangebench.types import INTENTS

    t0 = time.perf_counter()
    cfg = DataConfig(n_motions_per_class=n_motions_per_class, views_per_motion=views_per_motion, keypoints=keypoints,
                     classes=tuple(classes or INTENTS), variety=variety, definition_jitter=definition_jitter,
                     none_view_factor=none_view_factor)
    ws = make_windows("train", seed, cfg, source=source, on_progress=on_data)
    t_data = time.perf_counter() - t0
    tcfg = TrainConfig(model=model, epochs=epochs, batch_size=batch_size, lr=lr, seed=seed, threads=threads)
    net, history = train_model(ws.tensors(), tcfg, n_classes=len(cfg.classes), window=cfg.window,
                               horizon=cfg.horizon, hparams=hparams, on_epoch=on_epoch)
    info = {"seed": seed, "train": tcfg.to_dict(), "data": cfg.to_dict(), "n_windows": len(ws),
            "hparams": {**DEFAULT_HPARAMS[model], **(hparams or {})},
            "loss": {"lambda_kp": LAMBDA_KP, "lambda_cls": LAMBDA_CLS, "optimizer": "Adam"},
            "history": history, "seconds": {"data": t_data, "train": time.perf_counter() - t0 - t_data}}
    return net, info
