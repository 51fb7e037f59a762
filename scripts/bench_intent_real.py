#!/usr/bin/env python
"""The intent classifier on real motion capture: every clip of the ``clips.json`` folders in
``avatars/motions/`` (CMU subjects 1, 2, 5, 13, 49, 102 and 131: walking, running, hopping,
turning, exercise and 4 s of jumping jacks; subjects 60/61: salsa), each labelled span seen by
a hovering drone at 12 m altitude from 15 m and 30 m ground range, with clean keypoints.

    .venv/bin/python scripts/bench_intent_real.py [--intent-model PATH] [--json OUT]

Per clip-view: the majority vote over 60-frame windows every 10 frames and the vote over the
windows the classifier's abstain rule answers, as ``eval`` reads a character
(``rangebench.intent.real.clip_view_rows``). Per source group (``clips.json`` ``group``):
walkers (``none`` spans) read as ``none`` or abstained, signallers read as an intent,
signallers right, and c10 of right vs wrong windows (means with counts). The salsa clips
(``cmu-60-61``) informed earlier tuning; a model fine-tuned on real clips has seen every group
here unless it is a leave-one-source-out fold (``scripts/train_intent_real.py loso``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rangebench.intent import load_classifier  # noqa: E402
from rangebench.intent.real import clip_view_rows, load_real_clips, summarise_by_group  # noqa: E402

MOTIONS = ROOT / "avatars" / "motions"


def real_folders() -> list[Path]:
    """The real-motion folders (those with a ``clips.json``)."""
    return sorted(p.parent for p in MOTIONS.glob("*/clips.json"))


def run(model_path=None) -> dict:
    clf = load_classifier(model_path)
    rows = clip_view_rows(clf, load_real_clips(real_folders()))
    return {"classifier": clf.path, "trained_on": clf.describe()["trained_on"],
            "abstain_rule": {k: v for k, v in (clf.meta.get("abstain") or {}).items() if k in ("p_min", "c10_min")}
            or None, "by_group": summarise_by_group(rows), "rows": rows}


def _kn(r: dict) -> str:
    return "-" if not r["n"] else f"{r['k']}/{r['n']} ({r['rate']:.0%})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--intent-model", default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    r = run(args.intent_model)
    for row in r["rows"]:
        print(f"{row['clip']} {row['span']} {row['ground_range_m']:4.0f} m ({row['person_height_px']:5.1f} px) "
              f"true {row['true']:13s} all windows {row['intent']!s:17s} answered {row['intent_answered']!s:17s}")
    print(f"abstain rule {r['abstain_rule']}; trained on: {r['trained_on']}")
    print(f"{'group':10s} {'views':>5s}  {'walkers none/abstained':>24s}  {'signallers intent':>18s}  "
          f"{'signallers right':>17s}  c10 right / wrong windows")
    for g, s in r["by_group"].items():
        c = s["c10"]
        fmt = lambda x: "-" if x is None else f"{x:.2f}"  # noqa: E731
        print(f"{g:10s} {s['clip_views']:5d}  {_kn(s['walkers_none_or_abstained']):>24s}  "
              f"{_kn(s['signallers_read_as_intent']):>18s}  {_kn(s['signallers_right']):>17s}  "
              f"{fmt(c['right_mean'])} (n={c['n_right']}) / {fmt(c['wrong_mean'])} (n={c['n_wrong']})")
    if args.json:
        from rangebench.runio import write_json_atomic

        write_json_atomic(args.json, r)


if __name__ == "__main__":
    from rangebench.env import configure

    configure()  # offline / headless settings (import rangebench sets none)
    main()
