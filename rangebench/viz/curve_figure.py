"""The detector-curve figure: detection rate and visible keypoints vs person pixel height."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rangebench.runio import atomic_path


def detector_curve_figure(doc: dict, path: str | Path) -> Path:
    """Two panels from a ``detect.curve`` document: measured detection rate per height
    bin with the logistic fit and the reliable band, and mean keypoints > 0.5 of the
    detected samples per bin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bins = doc["bins"]
    h = np.array([b["mean_height_px"] for b in bins])
    rate = np.array([b["detection_rate"] for b in bins])
    kp = np.array([np.nan if b["mean_keypoints_gt_0.5"] is None else b["mean_keypoints_gt_0.5"] for b in bins])
    fit, band = doc["fit"], doc["reliable_band"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    hh = np.geomspace(max(1.0, h.min() * 0.8), h.max() * 1.2, 200)
    p = 1 / (1 + np.exp(-fit["k"] * (np.log(hh) - math.log(fit["h50_px"]))))
    a1.plot(h, rate, "o", color="tab:blue", label="measured (per height bin)")
    a1.plot(hh, p, "-", color="tab:orange", label=f"logistic fit, h50 = {fit['h50_px']:.0f} px")
    a1.axvspan(band["lo_px"], band["hi_px"], color="tab:green", alpha=0.12,
               label=f"reliable band p >= {band['p_reliable']:g}: {band['lo_px']:.0f}-{band['hi_px']:.0f} px")
    ticks = [t for t in (15, 25, 50, 100, 200, 400) if hh.min() <= t <= hh.max()]
    for ax in (a1, a2):
        ax.set_xscale("log")
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.minorticks_off()
    a1.set_ylim(-0.03, 1.03)
    a1.set_xlabel("person height (px, at the model's input scale)")
    a1.set_ylabel("detection probability (IoU >= 0.3)")
    a1.legend(fontsize=8, loc="lower right")
    a2.plot(h, kp, "s-", color="tab:purple")
    a2.set_xlim(a1.get_xlim())
    a2.set_ylim(0, 17.5)
    a2.set_xlabel("person height (px, at the model's input scale)")
    a2.set_ylabel("mean keypoints > 0.5 (detected samples)")
    conf = _conf_label(doc).replace(" conf", ", conf")
    fig.suptitle(f"detector curve: {doc['model']} ({doc['backend']}, imgsz {doc['imgsz']}{conf}), "
                 f"{doc['n_samples']} rendered avatars", fontsize=10)
    return _save(fig, path)


_STYLE = {"avatar": ("o", "-"), "real cutout": ("^", "--"), "rendered cutout": ("s", ":"), "cutout": ("s", ":")}


def _kind_series(doc: dict) -> dict:
    """``{kind: (bins, fit)}`` of a document; an old one (no ``kinds``) is all avatars."""
    kinds = doc.get("kinds") or {"avatar": {"bins": doc["bins"], "fit": doc["fit"]}}
    return {k: (v["bins"], v.get("fit")) for k, v in kinds.items()}


def detector_curves_figure(docs: list[dict], path: str | Path) -> Path:
    """Detection rate (left) and visible keypoints (right) vs person height of several
    models' curve documents measured on the same samples: one colour per model, one
    marker and line style per kind of sample (avatar, real cutout)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 4.6))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    lo, hi = math.inf, 0.0
    for c, doc in zip(colours, docs):
        for kind, (bins, fit) in _kind_series(doc).items():
            if not bins:
                continue
            marker, line = _STYLE.get(kind, ("x", "-."))
            h = np.array([b["mean_height_px"] for b in bins])
            rate = np.array([b["detection_rate"] for b in bins])
            kp = np.array([np.nan if b["mean_keypoints_gt_0.5"] is None else b["mean_keypoints_gt_0.5"] for b in bins])
            lo, hi = min(lo, h.min()), max(hi, h.max())
            label = f"{doc['model']}{_conf_label(doc)}, {kind}"
            if fit:
                hh = np.geomspace(max(1.0, h.min() * 0.8), h.max() * 1.2, 200)
                a1.plot(hh, 1 / (1 + np.exp(-fit["k"] * (np.log(hh) - math.log(fit["h50_px"])))), line, color=c,
                        alpha=0.8)
                label += f" (h50 {fit['h50_px']:.0f} px)"
            a1.plot(h, rate, marker, color=c, label=label, mfc="none" if kind != "avatar" else c)
            a2.plot(h, kp, marker + line, color=c, label=label, mfc="none" if kind != "avatar" else c)
    ticks = [t for t in (15, 25, 50, 100, 200, 400) if lo * 0.8 <= t <= hi * 1.2]
    for ax in (a1, a2):
        ax.set_xscale("log")
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel("person height (px, at the model's input scale)")
    a1.set_ylim(-0.03, 1.03)
    a1.set_ylabel("detection probability (IoU >= 0.3)")
    a1.legend(fontsize=7, loc="lower right")
    a2.set_ylim(0, 17.5)
    a2.set_ylabel("mean keypoints > 0.5 (detected samples)")
    n = ", ".join(f"{k} {v['n_samples']}" for k, v in (docs[0].get("kinds") or {}).items())
    fig.suptitle(f"detector curves on the same samples ({n or str(docs[0]['n_samples']) + ' avatars'}), "
                 f"imgsz {docs[0]['imgsz']}", fontsize=10)
    return _save(fig, path)


def _conf_label(doc: dict) -> str:
    """`` conf 0.5`` when the curve was measured at another score threshold than 0.25."""
    conf = doc.get("conf")
    return "" if conf in (None, 0.25) else f" conf {conf:g}"


def _save(fig, path: str | Path) -> Path:
    """Lay out, write the PNG atomically (never a half-written file under the name), close."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)
