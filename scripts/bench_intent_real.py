#!/usr/bin/env python
"""The intent classifier on real motion capture: the six CMU salsa clips shipped in
``avatars/motions/cmu-salsa`` (intent ``dancing``), each seen by a hovering drone at 12 m
altitude from 15 m and 30 m ground range (12 clip-views), with clean keypoints.

    .venv/bin/python scripts/bench_intent_real.py [--intent-model PATH] [--json OUT]

Per clip-view: the majority vote over 60-frame windows every 10 frames and the mean c10,
and the vote over the windows the classifier's abstain rule answers (as ``eval`` reads a
character: none answered = abstained); per window: correct or not with its c10. Reports
clip-views read as ``dancing`` (target >= 10/12), those the rule answers and how many of
them as ``dancing``, window accuracy, and c10 for right vs wrong windows (means with counts).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rangebench.bodies.bvh import import_bvh  # noqa: E402
from rangebench.bodies.keypoints import coco_keypoints_3d  # noqa: E402
from rangebench.intent import load_classifier, sequence_intent  # noqa: E402
from rangebench.intent.data import fixed_view_track  # noqa: E402

SALSA = ROOT / "avatars" / "motions" / "cmu-salsa"
VIEWS = ({"altitude_m": 12.0, "ground_range_m": 15.0}, {"altitude_m": 12.0, "ground_range_m": 30.0})


def _mean(v):
    return float(np.mean(v)) if len(v) else None


def run(model_path=None) -> dict:
    clf = load_classifier(model_path)
    rows, win_c10, win_answered = [], {"right": [], "wrong": []}, []
    for f in sorted(SALSA.glob("*.bvh.gz")):
        motion, _ = import_bvh(f, intent="dancing")
        kp = coco_keypoints_3d(motion, body_height_m=1.7)
        for v in VIEWS:
            xy, conf, hpx = fixed_view_track(kp, **v)
            r = sequence_intent(clf, xy, conf, np.ones(len(xy), bool))
            ok = [w == "dancing" for w in r["window_intents"]]
            for c, k in zip(r["window_c10"], ok):
                win_c10["right" if k else "wrong"].append(c)
            win_answered += [k for k, a in zip(ok, r["window_answered"]) if a]
            rows.append({"clip": f.name.split(".")[0], **v, "person_height_px": round(hpx, 1),
                         "intent": r["intent"], "correct": r["intent"] == "dancing", "c10": r["c10"],
                         "intent_answered": r["intent_answered"], "abstained": r["abstained"],
                         "n_windows_answered": r["n_windows"] - r["n_abstained"],
                         "n_windows": r["n_windows"], "window_accuracy": float(np.mean(ok)),
                         "window_intents": {k: r["window_intents"].count(k) for k in set(r["window_intents"])}})
    right = [r["c10"] for r in rows if r["correct"]]
    wrong = [r["c10"] for r in rows if not r["correct"]]
    answered = [r for r in rows if not r["abstained"]]
    return {"classifier": clf.path, "classes": list(clf.classes),
            "abstain_rule": {k: v for k, v in (clf.meta.get("abstain") or {}).items() if k in ("p_min", "c10_min")}
            or None,
            "clip_views_answered": len(answered),
            "clip_views_answered_dancing": sum(r["intent_answered"] == "dancing" for r in answered),
            "windows_answered": len(win_answered), "window_accuracy_answered": _mean(win_answered),
            "clip_views_dancing": sum(r["correct"] for r in rows), "clip_views": len(rows),
            "window_accuracy": _mean([a for r in rows for a in [r["window_accuracy"]] * r["n_windows"]]),
            "c10_clip_view": {"right_mean": _mean(right), "n_right": len(right), "wrong_mean": _mean(wrong),
                              "n_wrong": len(wrong)},
            "c10_window": {"right_mean": _mean(win_c10["right"]), "n_right": len(win_c10["right"]),
                           "wrong_mean": _mean(win_c10["wrong"]), "n_wrong": len(win_c10["wrong"])},
            "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--intent-model", default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    r = run(args.intent_model)
    for row in r["rows"]:
        print(f"{row['clip']} {row['ground_range_m']:4.0f} m ({row['person_height_px']:5.1f} px): {row['intent']!s:18s}"
              f" c10 {row['c10']:.2f}  windows dancing {row['window_accuracy']:.2f}  {row['window_intents']}")
    print(f"clip-views read as dancing: {r['clip_views_dancing']}/{r['clip_views']}; window accuracy "
          f"{r['window_accuracy']:.3f}")
    print(f"abstain rule {r['abstain_rule']} (as eval applies it): {r['clip_views_answered']}/{r['clip_views']} "
          f"clip-views answered, {r['clip_views_answered_dancing']} of them as dancing; "
          f"{r['windows_answered']}/{sum(x['n_windows'] for x in r['rows'])} windows answered, "
          f"{r['window_accuracy_answered']:.3f} of those as dancing")
    for k in ("c10_clip_view", "c10_window"):
        c = r[k]
        fmt = lambda x: "-" if x is None else f"{x:.3f}"  # noqa: E731
        print(f"{k}: right {fmt(c['right_mean'])} (n={c['n_right']}), wrong {fmt(c['wrong_mean'])} (n={c['n_wrong']})")
    if args.json:
        from rangebench.runio import write_json_atomic

        write_json_atomic(args.json, r)


if __name__ == "__main__":
    from rangebench.env import configure

    configure()  # offline / headless settings (import rangebench sets none)
    main()
