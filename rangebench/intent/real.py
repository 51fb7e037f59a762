"""Real motion capture for intent training and evaluation.

A real-motion folder (``avatars/motions/<source>/``) holds BVH clips and ``clips.json``::

    {"repository": "owner/name", "commit": "...",
     "clips": {"131_01.bvh.gz": {"trial": "131_01", "group": "cmu-131",
                                 "description": "Start Walk Stop",
                                 "spans": [[0, null, "none"]]}}}

``spans`` label frame ranges ``[start, end)`` of the clip as imported (30 fps, after the
importer skips a leading T-pose; ``null`` = to the end) with an intent or ``none``; frames
outside every span are not used. ``group`` is the unit that leave-one-source-out holds out
(a CMU subject, or a pair of subjects captured together). ``looked_at: true`` marks clips
that informed earlier tuning (they are still evaluated, and reported apart).

Clips become 3-D COCO keypoints (``bvh.import_bvh`` then ``keypoints.coco_keypoints_3d`` on
a 1.7 m body) and then either training windows from random drone views (``real_windows``,
the same views, corruption and gap handling as the procedural set) or the fixed drone views
that ``scripts/bench_intent_real.py`` uses (``clip_view_rows``: 12 m altitude, 15 and 30 m
ground range, clean keypoints, the sequence vote and abstain rule exactly as ``eval``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rangebench.errors import file_error
from rangebench.types import CLASSES

INDEX = "clips.json"
VIEWS = ({"altitude_m": 12.0, "ground_range_m": 15.0}, {"altitude_m": 12.0, "ground_range_m": 30.0})
REAL_SEED_BASE = 90_000_000  # motion ids of real segments (never a procedural motion seed)


@dataclass
class RealClip:
    """One labelled capture: ``kp`` (T, 17, 3) metres, character frame, 30 fps."""

    folder: str
    file: str
    trial: str
    group: str
    description: str
    spans: list[tuple[int, int, str]]
    kp: np.ndarray
    looked_at: bool = False


def _spans(raw, n: int, where: str) -> list[tuple[int, int, str]]:
    out = []
    for sp in raw:
        if not (isinstance(sp, list) and len(sp) == 3 and sp[2] in CLASSES):
            raise file_error(where, f"span {sp!r}: expected [start, end or null, intent]")
        a, b = int(sp[0]), n if sp[1] is None else min(int(sp[1]), n)
        if b > a:
            out.append((a, b, sp[2]))
    return out


def clip_keypoints(path: Path) -> np.ndarray:
    """3-D COCO keypoints (T, 17, 3) of a BVH clip on a 1.7 m body, 30 fps."""
    from rangebench.bodies.bvh import import_bvh
    from rangebench.bodies.keypoints import coco_keypoints_3d

    motion, _ = import_bvh(path)
    return np.asarray(coco_keypoints_3d(motion, body_height_m=1.7), np.float32)


def load_real_folder(folder: str | Path, keypoints=clip_keypoints) -> list[RealClip]:
    """The clips of one real-motion folder, imported with ``keypoints`` (see the module
    docstring)."""
    folder = Path(folder)
    idx = folder / INDEX
    try:
        meta = json.loads(idx.read_text())
    except (OSError, ValueError) as e:
        raise file_error(idx, f"cannot read the clip index ({e})") from None
    clips = []
    for name, c in sorted((meta.get("clips") or {}).items()):
        kp = keypoints(folder / name)
        clips.append(RealClip(str(folder), name, c.get("trial", name.split(".")[0]), c["group"],
                              c.get("description", ""), _spans(c["spans"], len(kp), f"{idx}: {name}"), kp,
                              bool(c.get("looked_at", False))))
    return clips


def load_real_clips(folders, keypoints=clip_keypoints) -> list[RealClip]:
    """Every clip of several real-motion folders."""
    return [c for f in folders for c in load_real_folder(f, keypoints)]


def groups_of(clips: list[RealClip]) -> list[str]:
    """The distinct groups, in first-seen order."""
    return list(dict.fromkeys(c.group for c in clips))


def segments(clips: list[RealClip], classes, min_frames: int) -> list[tuple[np.ndarray, int, int]]:
    """(keypoints (n, 17, 3), class index, motion id) of every labelled span of at least
    ``min_frames`` frames whose intent is one of ``classes``."""
    out = []
    for i, c in enumerate(clips):
        for j, (a, b, intent) in enumerate(c.spans):
            if intent in classes and b - a >= min_frames:
                out.append((c.kp[a:b].astype(float), list(classes).index(intent), REAL_SEED_BASE + 100 * i + j))
    return out


def real_windows(clips: list[RealClip], seed: int, cfg, *, views_per_second: float = 1.0, level=None):
    """Training windows of real clips: random drone views as ``data.make_windows`` makes
    them (``cfg``: a ``DataConfig``), ``views_per_second`` x each span's length in views."""
    from rangebench.intent.data import _WINDOW_KEYS, add_views, window_set

    rng = np.random.default_rng([7, seed])
    out: dict[str, list] = {k: [] for k in _WINDOW_KEYS}
    for kp, ci, ms in segments(clips, cfg.classes, cfg.window + cfg.horizon):
        n_views = max(1, int(math.ceil(views_per_second * len(kp) / cfg.fps)))
        add_views(rng, kp, ci, ms, n_views, cfg, level, out)
    return window_set(out, cfg.classes)


def clip_view_rows(clf, clips: list[RealClip], views=VIEWS) -> list[dict]:
    """One row per (clip span, view): the sequence vote, the abstain rule's verdict and c10
    per window, on clean keypoints of a hovering drone (``data.fixed_view_track``)."""
    from rangebench.intent import sequence_intent
    from rangebench.intent.data import fixed_view_track

    rows = []
    for c in clips:
        for a, b, intent in c.spans:
            if b - a < clf.window:
                continue
            for v in views:
                xy, conf, hpx = fixed_view_track(c.kp[a:b].astype(float), **v)
                r = sequence_intent(clf, xy, conf, np.ones(len(xy), bool))
                rows.append({"clip": c.trial, "group": c.group, "span": [a, b], "true": intent,
                             "looked_at": c.looked_at, **v, "person_height_px": round(hpx, 1),
                             "intent": r["intent"], "intent_answered": r["intent_answered"],
                             "abstained": r["abstained"], "c10": r["c10"], "n_windows": r["n_windows"],
                             "window_intents": r["window_intents"], "window_c10": r["window_c10"],
                             "window_answered": r["window_answered"]})
    return rows


def _rate(k: int, n: int) -> dict:
    return {"k": int(k), "n": int(n), "rate": (k / n) if n else None}


def summarise(rows: list[dict]) -> dict:
    """The issue's figures over clip-view rows, as ``eval`` reads a character:

    - ``walkers_none_or_abstained``: true ``none`` rows answered ``none`` or abstained;
    - ``signallers_read_as_intent``: signalling rows answered with an intent (not ``none``);
    - ``signallers_right``: signalling rows answered with their own intent;
    - ``c10``: mean window c10 of right vs wrong windows (rule off) with counts.
    """
    walk = [r for r in rows if r["true"] == "none"]
    sig = [r for r in rows if r["true"] != "none"]
    answered_intent = [r for r in sig if not r["abstained"] and r["intent_answered"] not in (None, "none")]
    right, wrong = [], []
    for r in rows:
        for w, c in zip(r["window_intents"], r["window_c10"]):
            (right if w == r["true"] else wrong).append(c)
    return {"clip_views": len(rows),
            "walkers_none_or_abstained": _rate(sum(r["abstained"] or r["intent_answered"] == "none" for r in walk),
                                               len(walk)),
            "signallers_read_as_intent": _rate(len(answered_intent), len(sig)),
            "signallers_right": _rate(sum(r["intent_answered"] == r["true"] for r in sig), len(sig)),
            "all_right_or_abstained_walkers": _rate(
                sum((r["abstained"] or r["intent_answered"] == "none") if r["true"] == "none"
                    else r["intent_answered"] == r["true"] for r in rows), len(rows)),
            "c10": {"right_mean": float(np.mean(right)) if right else None, "n_right": len(right),
                    "wrong_mean": float(np.mean(wrong)) if wrong else None, "n_wrong": len(wrong)}}


def summarise_by_group(rows: list[dict]) -> dict:
    """``summarise`` per group and over all rows (``"all"``)."""
    out = {g: summarise([r for r in rows if r["group"] == g]) for g in dict.fromkeys(r["group"] for r in rows)}
    out["all"] = summarise(rows)
    return out
