"""Matplotlib figures (Agg, files only)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rangebench.runio import atomic_path

SERIES_STYLE = {"avatar": ("tab:blue", "o", "avatars (3D rendered)"),
                "real cutout": ("tab:orange", "s", "real cutouts (photos of real people, 2D billboards)"),
                "rendered cutout": ("tab:green", "D", "rendered cutouts (2D billboards)"),
                "cutout": ("tab:gray", "s", "cutouts (2D billboards, source not stated)"),
                "real": ("tab:red", "s", "real person (raw footage)")}


def _series_arrays(bins: list[dict], series: str, key: str, n_key: str = "n_characters"):
    e = [b for b in bins if b["series"] == series]
    v = np.array([b[key] if b.get(key) is not None else math.nan for b in e], float)
    ci = np.array([[math.nan if c is None else c for c in (b.get(f"{key}_ci") or [math.nan, math.nan])] for b in e],
                  float).reshape(-1, 2)
    ci = np.where(np.isfinite(ci), ci, np.nan)
    n = np.array([b.get(n_key) or 0 for b in e])
    return v, ci, n


def _no_intent_text(bins: list[dict]) -> str:
    """What the intent panel says when no character was answered."""
    n_ab = int(sum(b.get("n_intent_abstained", 0) for b in bins))
    if not n_ab:
        return "no intent predictions"
    who = "the one scored character" if n_ab == 1 else f"all {n_ab} scored characters"
    return f"no intent answered: the classifier abstained on {who}"


def park_figure(path: str | Path, bins: list[dict], *, title: str = "", subtitle: str = "",
                intent_note: str | None = "no intent model", fits: dict | None = None,
                intent_footnote: str | None = None,
                unmatched: dict | None = None, intent_caption: str | None = None) -> Path:
    """Three panels like the paper's Park figure: detection rate, visible keypoints and
    intent accuracy per distance bin, one line per source series with 95% bootstrap
    intervals; empty bins are gaps, bins of fewer than 3 characters hollow (no interval).
    ``subtitle``: e.g. the stride note. ``fits``: series -> eval's series summary
    (``d50_m``, ``d50_ci_m``, ``d90_m``, ``d90_ci_m``, ``curve``): the fitted detection
    curve with its 95% band on the first panel, D50 / D90 markers with interval whiskers,
    and the D50 named in the legend;
    ``intent_footnote``: a line under the intent panel (e.g. why a series has no intent).
    ``unmatched``: eval's unmatched-detections summary (``evaluate.unmatched``), drawn as a fourth panel.
    ``intent_caption`` names the intent classifier (what it is, its classes, what it was
    trained on) and how many characters it answered over the intent panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(dict.fromkeys(b["bin"] for b in bins))
    series = list(dict.fromkeys(b["series"] for b in bins))
    x = np.arange(len(labels))
    fp_bins = [b for b in (unmatched or {}).get("bins", []) if b["bin"] in labels]
    n_panels = 4 if fp_bins else 3
    fig, axes = plt.subplots(1, n_panels, figsize=(16 if n_panels == 3 else 21.4, 5.2), layout="constrained")
    panels = [("detection_rate", "detection rate (IoU >= 0.3)", (-0.03, 1.12)),
              ("visible_keypoints", "keypoints with conf > 0.5 (of 17)", (-0.5, 17.5)),
              ("intent_accuracy", "intent accuracy (solid); read as signalling:\n"
                                  "signallers (--), non-signallers (:)", (-0.03, 1.05))]
    offsets = np.linspace(-0.12, 0.12, max(len(series), 1)) if len(series) > 1 else [0.0]
    for ax, (key, ylabel, ylim) in zip(axes, panels):
        any_value = False
        for off, s in zip(offsets, series):
            color, marker, name = SERIES_STYLE.get(s, ("tab:gray", "^", s))
            v, ci, n = _series_arrays(bins, s, key)
            if np.isfinite(v).any():
                any_value = True
            err = np.abs(np.stack([v - ci[:, 0], ci[:, 1] - v]))
            err = np.where(np.isfinite(err), err, 0)
            n_tot = int(np.sum([b["n_characters"] for b in bins if b["series"] == s]))
            ax.errorbar(x + off, v, yerr=err, color=color, marker=marker, ms=5, lw=1.6, capsize=3,
                        label=f"{name} (n={n_tot}{_d50_text(s, fits)})")
            mark_few_bins(ax, x + off, v, n, color, marker)
        ax.set_xticks(x, labels, rotation=45, ha="right")
        ax.set_xlim(-0.6, len(labels) - 0.4)
        ax.set_xlabel("slant range to the foot point (m)")
        ax.set_ylabel(ylabel)
        ax.set_ylim(*ylim)
        ax.grid(alpha=0.3)
        if key == "intent_accuracy":
            intent_panel(ax, bins, series, x, offsets, intent_note=intent_note, any_value=any_value,
                         footnote=intent_footnote, caption=intent_caption)
    fp_legend = unmatched_panel(axes[3], fp_bins, labels, unmatched["overall"]) if fp_bins else ([], [])
    axes[0].axhline(0.5, color="0.5", lw=0.8, ls="--")
    # characters per bin, per series, along the top of the first panel: how much each marker rests on
    for row, s in enumerate(series):
        color = SERIES_STYLE.get(s, ("tab:gray",))[0]
        _, _, n = _series_arrays(bins, s, "detection_rate")
        for xi, ni in zip(x, n):
            if ni:
                axes[0].text(xi, 0.985 - 0.045 * row, str(int(ni)), color=color, fontsize=7, ha="center",
                             va="top", transform=axes[0].get_xaxis_transform())
    axes[0].text(1.0, 1.01, "n per bin", fontsize=7, ha="right", va="bottom", color="0.4",
                 transform=axes[0].transAxes)
    fitted_curves(axes[0], fits or {}, bins)
    d50_markers(axes[0], fits or {}, bins)
    handles, names = axes[0].get_legend_handles_labels()
    handles, names = handles + fp_legend[0], names + fp_legend[1]
    handles, names = handles + _key_handles(axes), names + [h.get_label() for h in _key_handles(axes)]
    # one legend under the panels, so that it never hides a marker
    fig.legend(handles, names, loc="outside lower center", ncol=min(max(len(names), 1), 2), fontsize=10, frameon=False)
    fig.suptitle(f"{title} ({subtitle})" if subtitle else title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)


def intent_panel(ax, bins: list[dict], series: list[str], x, offsets, *, intent_note: str | None, any_value: bool,
                 footnote: str | None, caption: str | None) -> None:
    """The intent panel's extras over its accuracy lines: the rescue question
    (``signalling_overlay``), the centred note when there is no intent (``intent_note``,
    or no answered character), the footnote (why a series has no intent or no
    false-signal rate) and the classifier's caption as the title."""
    import textwrap

    if not intent_note:
        rescue = signalling_overlay(ax, bins, series, x, offsets)
        footnote = "; ".join(([footnote] if footnote else []) + rescue) or None
    if intent_note or not any_value:
        ax.text(0.5, 0.5, textwrap.fill(intent_note or _no_intent_text(bins), 34),
                transform=ax.transAxes, ha="center", va="center", fontsize=12, color="0.4")
    if footnote:
        ax.text(0.5, 0.03, textwrap.fill(footnote, 48), transform=ax.transAxes, ha="center",
                va="bottom", fontsize=8.5, color="0.35")
    if caption:
        ax.set_title(textwrap.fill(caption, 72), fontsize=7.5, color="0.25")


FEW_CHARACTERS = 3  # bins with fewer characters are drawn hollow: they carry no interval
# the rescue question on the intent panel: (rate, count, line style, marker, gid)
SIGNALLING_LINES = (("signal_detection_rate", "n_signallers", "--", "^", "signal_detection"),
                    ("false_signal_rate", "n_nonsignallers", ":", "X", "false_signal"))


def signalling_overlay(ax, bins: list[dict], series: list[str], x, offsets) -> list[str]:
    """The rescue question next to 11-class accuracy on the intent panel, per series in its
    colour: signallers read as signalling (dashed, ▲) and non-signallers read as
    signalling (dotted, ✕), 95% intervals, hollow below 3 characters. Returns a note per
    series that the classifier read but that has no non-signallers (no false-signal line)."""
    notes = []
    for off, s in zip(offsets, series):
        color = SERIES_STYLE.get(s, ("tab:gray",))[0]
        read = [int(sum(b.get(n) or 0 for b in bins if b["series"] == s)) for _, n, *_ in SIGNALLING_LINES]
        if not any(read):
            continue
        for (key, n_key, ls, marker, gid), n_read in zip(SIGNALLING_LINES, read):
            if not n_read:
                notes.append(f"{s}: no false-signal rate (no `none` characters: run place --with-none)"
                             if gid == "false_signal" else f"{s}: no signaller read")
                continue
            v, ci, n = _series_arrays(bins, s, key, n_key)
            err = np.abs(np.stack([v - ci[:, 0], ci[:, 1] - v]))
            ax.errorbar(x + off + 0.04, v, yerr=np.where(np.isfinite(err), err, 0), color=color, marker=marker,
                        ms=5, lw=1.2, ls=ls, capsize=2, alpha=0.85, gid=gid)
            mark_few_bins(ax, x + off + 0.04, v, np.where(n > 0, n, FEW_CHARACTERS), color, marker)
    return notes


def mark_few_bins(ax, x, v, n, color, marker):
    """Redraw the markers of bins with fewer than ``FEW_CHARACTERS`` characters hollow: a
    point without statistical weight must look like one. Returns the Line2D (None when
    there is no such bin)."""
    few = (np.asarray(n) < FEW_CHARACTERS) & np.isfinite(v)
    if not few.any():
        return None
    return ax.plot(np.asarray(x)[few], np.asarray(v)[few], ls="none", marker=marker, ms=6, mfc="white", mec=color,
                   mew=1.4, zorder=3, gid="few")[0]


def fitted_curves(ax, fits: dict, bins: list[dict]) -> list:
    """Each series' fitted detection curve (``curve`` of its summary) with its 95% band,
    on the categorical bin axis. Returns the curve lines."""
    lines = []
    for s, v in fits.items():
        c = (v or {}).get("curve")
        if not c:
            continue
        color = SERIES_STYLE.get(s, ("tab:gray",))[0]
        xs = [_range_to_x(r, bins) for r in c["range_m"]]
        ax.fill_between(xs, c["lo"], c["hi"], color=color, alpha=0.13, lw=0, gid="band")
        lines.append(ax.plot(xs, c["p"], color=color, lw=1.1, ls="-", alpha=0.8, gid="fit")[0])
    return lines


def d50_markers(ax, fits: dict, bins: list[dict]) -> list:
    """Per series a ▼ at its D50 on the 0.5 line and a ▽ at its D90 on the 0.9 line, each
    with its interval as a whisker, at their fractional bin positions; the D50 is
    labelled ``"54 m"`` in the series colour. Labels that would overlap are stacked
    upwards (checked with the renderer's text bounding boxes), so close ranges stay
    readable. ``fits``: series -> summary with ``d50_m``/``d50_ci_m``/``d90_m``/``d90_ci_m``.
    Returns the label Text objects."""
    texts = []
    for s, v in sorted(fits.items(), key=lambda kv: (kv[1].get("d50_m") is None, kv[1].get("d50_m") or 0.0)):
        color = SERIES_STYLE.get(s, ("tab:gray",))[0]
        for key, level, marker in (("d90", 0.9, "v"), ("d50", 0.5, "v")):
            r = v.get(f"{key}_m")
            if r is None or not np.isfinite(r):
                continue
            pos = _range_to_x(r, bins)
            lo, hi = v.get(f"{key}_ci_m") or [None, None]
            if lo is not None and hi is not None:
                ax.plot([_range_to_x(lo, bins), _range_to_x(hi, bins)], [level, level], color=color, lw=2.2,
                        alpha=0.7, solid_capstyle="butt", gid=f"{key}_ci")
            ax.plot([pos], [level], marker=marker, color=color, mfc=color if key == "d50" else "white", ms=10,
                    ls="none", gid=key)
            if key == "d50":
                texts.append(ax.annotate(f"{r:.0f} m", (pos, 0.5), textcoords="offset points", xytext=(4, 6),
                                         color=color, fontsize=9))
    _unoverlap(ax.figure, texts)
    return texts


def _unoverlap(fig, texts, pad_pt: float = 2.0) -> None:
    """Move each text up (in offset points) until its box overlaps none placed before it."""
    if len(texts) < 2:
        return
    fig.draw_without_rendering()  # run the layout engine first: positions as saved
    renderer = fig.canvas.get_renderer()
    placed = []
    for t in texts:
        for _ in range(len(texts) + 1):
            bb = t.get_window_extent(renderer)
            hit = next((p for p in placed if bb.overlaps(p)), None)
            if hit is None:
                break
            dy_pt = (hit.y1 - bb.y0) * 72.0 / fig.dpi + pad_pt
            x0, y0 = t.xyann
            t.xyann = (x0, y0 + dy_pt)
        placed.append(t.get_window_extent(renderer))


def _key_handles(axes) -> list:
    """Legend entries for the figure's marks that are not series: the fitted curve, the
    D50/D90 ▼ and the hollow few-character markers."""
    from matplotlib.lines import Line2D

    out = []
    gids = {ln.get_gid() for ax in axes for ln in ax.get_lines()}
    if "fit" in gids:
        out.append(Line2D([], [], color="0.3", lw=1.1, label="fitted logistic curve of detection vs log range, "
                                                             "95% band (character-cluster bootstrap)"))
    if "d50" in gids:
        out.append(Line2D([], [], ls="none", marker="v", color="0.3", ms=8,
                          label="D50 (filled) / D90 (open) from the fit, bar: 95% interval"))
    if "signal_detection" in gids:
        out.append(Line2D([], [], ls="--", marker="^", color="0.3", ms=6,
                          label="intent panel: signallers read as signalling (any intent but none; abstaining "
                                "misses), 95% interval"))
    if "false_signal" in gids:
        out.append(Line2D([], [], ls=":", marker="X", color="0.3", ms=6,
                          label="intent panel: non-signallers (true intent none) read as signalling, 95% interval"))
    if "few" in gids:
        out.append(Line2D([], [], ls="none", marker="o", mfc="white", mec="0.3", ms=6,
                          label="hollow: fewer than 3 characters in the bin (no interval)"))
    return out


def _d50_text(series: str, fits: dict | None) -> str:
    """``", D50 62 m [55, 70]"``, or ``", D50 not placed (57-183 m)"`` when the data only bracket it."""
    if not fits or series not in fits:
        return ""
    v = fits[series]
    r, ci = v.get("d50_m"), v.get("d50_ci_m") or [None, None]
    if r is not None and np.isfinite(r):
        more = v.get("sequences_for_5m")
        few = more is not None and (v.get("fit") or {}).get("n_characters", 99) < 20
        return (f", D50 {r:.0f} m" + (f" [{ci[0]:.0f}, {ci[1]:.0f}]" if None not in ci else "")
                + (f"; ~{more} sequences for +-5 m" if few else ""))
    br = v.get("d50_bracket_m") or [None, None]
    if br[0] is not None and br[1] is not None:
        return f", D50 not placed ({br[0]:.0f}-{br[1]:.0f} m)"
    if br[0] is not None:
        return f", D50 beyond {br[0]:.0f} m"
    return f", D50 before {br[1]:.0f} m" if br[1] is not None else ", D50 not placed"


def unmatched_panel(ax, fp_bins: list[dict], labels: list[str], overall: dict) -> tuple[list, list[str]]:
    """Unmatched detections per frame (left axis, 95% intervals) and precision (right axis)
    per bin of the detections' own foot range, on the figure's bin axis; returns the
    legend handles and names."""
    x = np.arange(len(labels))
    by = {b["bin"]: b for b in fp_bins}
    val = lambda b, k: math.nan if b is None or b.get(k) is None else float(b[k])  # noqa: E731
    u = np.array([val(by.get(lb), "unmatched_per_frame") for lb in labels])
    ci = np.array([by[lb].get("unmatched_per_frame_ci") or [math.nan] * 2 if lb in by else [math.nan] * 2
                   for lb in labels], float).reshape(-1, 2)
    ci = np.where(np.isfinite(ci), ci, np.nan)
    p = np.array([val(by.get(lb), "precision") for lb in labels])
    err = np.abs(np.stack([u - ci[:, 0], ci[:, 1] - u]))
    ax.errorbar(x, u, yerr=np.where(np.isfinite(err), err, 0), color="tab:red", marker="D", ms=5, lw=1.6,
                capsize=3, label="unmatched detections / frame")
    ax.set_xticks(x, labels, rotation=45, ha="right")
    ax.set_xlim(-0.6, len(labels) - 0.4)
    ax.set_xlabel("slant range to the detection's foot point (m)")
    ax.set_ylabel("unmatched detections per frame", color="tab:red")
    ax.set_ylim(bottom=0, top=max(0.1, float(np.nanmax(np.r_[ci[:, 1], u, 0.0])) * 1.15))
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(x, p, color="0.25", marker="o", ms=4, lw=1.2, ls="--", label="precision (matched / all)")
    ax2.set_ylim(-0.03, 1.05)
    ax2.set_ylabel("precision (matched / all detections)", color="0.25")
    per_frame, prec = overall.get("unmatched_per_frame"), overall.get("precision")
    ax.set_title("all frames: " + ("—" if per_frame is None else f"{per_frame:.2f}") + " unmatched/frame, precision "
                 + ("—" if prec is None else f"{prec:.2f}"), fontsize=9)
    h1, n1 = ax.get_legend_handles_labels()
    h2, n2 = ax2.get_legend_handles_labels()
    return h1 + h2, n1 + n2


def _range_to_x(r_m: float, bins: list[dict]) -> float:
    """Position of a range on the categorical bin axis (bin i spans i-0.5 .. i+0.5; an open
    last bin from ``lo`` spans lo .. 2 lo, and beyond that its right edge)."""
    edges = []
    for b in bins:
        if (b["lo_m"], b["hi_m"]) not in edges:
            edges.append((b["lo_m"], b["hi_m"]))
    for i, (lo, hi) in enumerate(edges):
        hi = math.inf if hi is None else hi  # an open last bin, as the JSON-plain table holds it
        if lo <= r_m < hi:
            if math.isinf(hi):
                return i - 0.5 + min(1.0, (r_m - lo) / max(lo, 1e-9))
            return i - 0.5 + (r_m - lo) / (hi - lo)
    return float(len(edges) - 1)
