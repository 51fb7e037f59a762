"""The ``rangebench compare`` figure: several evaluated runs' curves in one figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rangebench.runio import atomic_path

RUN_COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown", "tab:olive", "tab:cyan", "tab:pink")
SERIES_MARKERS = {"avatar": ("o", "-"), "cutout": ("s", "--"), "real": ("s", "--")}


def _err(v: np.ndarray, ci: np.ndarray) -> np.ndarray:
    e = np.abs(np.stack([v - ci[:, 0], ci[:, 1] - v]))
    return np.where(np.isfinite(e), e, 0)


def compare_figure(path: str | Path, curves: dict, *, title: str = "") -> Path:
    """Three panels on the shared bin axis: detection rate (95% intervals) with each run's
    D50 marked, visible keypoints (95% intervals), unmatched detections per frame (95%
    intervals). One colour per run (its legend label says what produced it), one marker
    and line style per series. ``curves``: ``evaluate.compare.compare_runs``'s result."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = curves["bins"]
    x = np.arange(len(labels))
    runs = curves["runs"]
    fig, axes = plt.subplots(1, 3, figsize=(17, 5.6), layout="constrained")
    offsets = np.linspace(-0.15, 0.15, len(runs)) if len(runs) > 1 else [0.0]
    n_labels = 0  # D50 labels so far: each one is stacked above the last, so none overlap
    for k, (run, off) in enumerate(zip(runs, offsets)):
        color = RUN_COLORS[k % len(RUN_COLORS)]
        for s, cur in run["series"].items():
            marker, ls = SERIES_MARKERS.get(s, ("^", ":"))
            for ax, key in ((axes[0], "detection_rate"), (axes[1], "visible_keypoints")):
                v = np.array(cur[key], float)
                ci = np.array(cur[f"{key}_ci"], float).reshape(-1, 2)
                ax.errorbar(x + off, v, yerr=_err(v, ci), color=color, marker=marker, ls=ls, ms=5, lw=1.5, capsize=3,
                            label=f"{run['label']} — {s}" if key == "detection_rate" else None)
            d50 = cur["d50_m"]
            if np.isfinite(d50):
                pos = _range_to_x(d50, curves["bin_edges_m"])
                axes[0].plot([pos], [0.5], marker="v", color=color, ms=10, ls="none")
                axes[0].annotate(f"{d50:.0f} m ({s})", (pos, 0.5), textcoords="offset points",
                                 xytext=(4, 6 + 11 * n_labels), color=color, fontsize=8)
                n_labels += 1
        v = np.array(run["unmatched_per_frame"], float)
        ci = np.array(run["unmatched_per_frame_ci"], float).reshape(-1, 2)
        if np.isfinite(v).any():
            axes[2].errorbar(x + off, v, yerr=_err(v, ci), color=color, marker="D", ms=5, lw=1.5, capsize=3)
    specs = ((axes[0], "detection rate (IoU >= 0.3)", (-0.03, 1.12), "slant range to the foot point (m)"),
             (axes[1], "keypoints with conf > 0.5 (of 17)", (-0.5, 17.5), "slant range to the foot point (m)"),
             (axes[2], "unmatched detections per frame", None, "slant range to the detection's foot point (m)"))
    for ax, ylabel, ylim, xlabel in specs:
        ax.set_xticks(x, labels, rotation=45, ha="right")
        ax.set_xlim(-0.6, len(labels) - 0.4)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        if ylim:
            ax.set_ylim(*ylim)
        else:
            ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].axhline(0.5, color="0.5", lw=0.8, ls="--")
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncol=1 if len(names) > 4 else 2, fontsize=9,
               frameon=False)
    fig.suptitle(title or "rangebench compare: " + " vs ".join(Path(r["run"]).name for r in runs))
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)


def _range_to_x(r_m: float, edges_m: list) -> float:
    """Position of a range on the categorical bin axis (bin i spans i-0.5 .. i+0.5)."""
    for i, (lo, hi) in enumerate(zip(edges_m[:-1], edges_m[1:])):
        hi = float("inf") if hi is None else float(hi)
        if lo <= r_m < hi:
            return float(i) if not np.isfinite(hi) else i - 0.5 + (r_m - lo) / (hi - lo)
    return float(len(edges_m) - 2)
