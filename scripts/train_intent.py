#!/usr/bin/env python
"""The recipe of the shipped intent checkpoint (reproducible: same seed -> same weights
and metrics on this torch build).

    .venv/bin/python scripts/train_intent.py                 # -> rangebench/data/intent/cnn_lstm.pt
    .venv/bin/python scripts/train_intent.py --model lstm --out /tmp/lstm.pt

Training set: the procedural motion library (``rangebench.bodies.motions``) with its
wider ``variety=True`` motions (timing, amplitude, walking or stepping while signalling,
one-handed versions, dance steps and spins), eleven classes (the ten intents and
``none``: walking, standing, looking around, shrugging, stretching, a phone...),
``--n-motions`` per class from the train split, ``--views`` random drone views each (half
mirrored; ``--none-view-factor`` times as many for the more varied ``none``), corruption levels mixed (0 / 0.5 / 1 / 1.5), keypoints from both definitions
(FK and the anny body's regressor, ``keypoints="mixed"``) plus per-view keypoint-definition
jitter (hip / shoulder width, hip and face height); windows with too little data are
dropped as the evaluator drops them. Model: dual-task (1.0 x keypoint L2 + 0.3 x
cross-entropy, Adam, cosine decay; 2 torch threads). A logit offset for ``none`` (the
smallest that gives none recall >= 0.9 with <= 10% of signalling windows called none) and
the abstain rule ((top probability, c10) thresholds) are chosen on validation windows
(train-split motions of another seed; clean for the offset, detector-level corruption for
the rule).
Held-out report: test-split motions of seed 1 at four corruption levels; written next to
the checkpoint as ``<name>.json``. No real motion is used for training. The shipped checkpoint
is this recipe's model fine-tuned with real motion capture afterwards (write this one elsewhere
with ``--out``, then ``scripts/train_intent_real.py loso --init it --out
rangebench/data/intent/cnn_lstm.pt --json loso.json``; docs/intent.md).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from rangebench.intent.classifier import DATA_DIR, IntentClassifier, load_classifier, save_checkpoint  # noqa: E402
from rangebench.intent.train import (  # noqa: E402
    choose_abstain_rule,
    choose_none_bias,
    evaluate_classifier,
    evaluate_windows,
    train_recipe,
)
from rangebench.runio import git_revision, write_json_atomic  # noqa: E402
from rangebench.types import CLASSES  # noqa: E402

RECIPE = {"model": "cnn_lstm", "epochs": 30, "seed": 0, "n_motions_per_class": 400, "views_per_motion": 8,
          "lr": 2e-3, "batch_size": 32, "keypoints": "mixed", "variety": True, "definition_jitter": True, "none_view_factor": 2,
          "threads": 2}
VALIDATION = {"seed": 9, "n_motions_per_class": 40, "views_per_motion": 3, "level": 1.0, "min_coverage": 0.7}


def validation_windows(classes, level: float):
    """Validation windows (train split, seed 9: motions neither in the training set nor in
    the held-out test split) at one corruption level."""
    from rangebench.intent.data import DataConfig, make_windows

    cfg = DataConfig(n_motions_per_class=VALIDATION["n_motions_per_class"],
                     views_per_motion=VALIDATION["views_per_motion"], keypoints=RECIPE["keypoints"],
                     classes=tuple(classes), variety=True, definition_jitter=True)
    return make_windows("train", VALIDATION["seed"], cfg, level=level)


def choose_bias(clf) -> dict:
    """The ``none`` logit offset, chosen on clean validation windows (the held-out target's
    level): none recall >= 0.9 with at most 10% of signalling windows called none."""
    ws = validation_windows(clf.classes, 0.0)
    m = evaluate_windows(clf, ws)
    rule = choose_none_bias(m["_probs"], ws.label, clf.classes)
    return {**rule, "chosen_on": f"validation windows: train split seed {VALIDATION['seed']}, {len(ws)} windows, "
                                 "clean keypoints"}


def choose_abstain(clf) -> dict:
    """The abstain rule, chosen on validation windows (train split, seed 9: motions
    neither in the training set nor in the held-out test split)."""
    ws = validation_windows(clf.classes, VALIDATION["level"])
    m = evaluate_windows(clf, ws)
    rule = choose_abstain_rule(m["_pred"], ws.label, m["_pmax"], m["_c10"], min_coverage=VALIDATION["min_coverage"])
    return {**rule, "chosen_on": f"validation windows: train split seed {VALIDATION['seed']}, "
                                 f"{len(ws)} windows, corruption level {VALIDATION['level']}"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=RECIPE["model"])
    ap.add_argument("--epochs", type=int, default=RECIPE["epochs"])
    ap.add_argument("--seed", type=int, default=RECIPE["seed"])
    ap.add_argument("--n-motions", type=int, default=RECIPE["n_motions_per_class"])
    ap.add_argument("--views", type=int, default=RECIPE["views_per_motion"])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--eval-seed", type=int, default=1)
    ap.add_argument("--eval-motions", type=int, default=20)
    ap.add_argument("--none-view-factor", type=int, default=RECIPE["none_view_factor"],
                    help="Views of each 'none' motion, as a multiple of --views.")
    ap.add_argument("--threads", type=int, default=RECIPE["threads"],
                    help="torch threads for training (the recipe's weights were made with 2; another count may "
                         "change the last digits)")
    ap.add_argument("--note", default="", help="Why this run differs from the recipe (kept in the JSON).")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    out = args.out or DATA_DIR / f"{args.model}.pt"
    t0 = time.perf_counter()
    net, info = train_recipe(args.model, epochs=args.epochs, seed=args.seed, n_motions_per_class=args.n_motions,
                             views_per_motion=args.views, lr=RECIPE["lr"], batch_size=RECIPE["batch_size"],
                             keypoints=RECIPE["keypoints"], classes=CLASSES, variety=RECIPE["variety"],
                             definition_jitter=RECIPE["definition_jitter"], none_view_factor=args.none_view_factor,
                             threads=args.threads)
    meta = {"classes": CLASSES, "window": net.window, "horizon": net.horizon, "model": args.model,
            "training": {"data": info["data"]}}
    bias = choose_bias(IntentClassifier(net, meta))
    meta["logit_bias"] = {"none": bias["none"]}
    clf = IntentClassifier(net, meta)
    abstain = choose_abstain(clf)
    clf.meta["abstain"] = abstain
    report = evaluate_classifier(clf, seed=args.eval_seed, n_motions_per_class=args.eval_motions, views_per_motion=3)
    info["held_out"] = {k: report[k] for k in ("seed", "n_windows", "accuracy", "macro_f1", "by_level")}
    info["held_out"]["none_rates"] = report.get("none_rates")
    info["recipe"] = "scripts/train_intent.py " + " ".join(sys.argv[1:])
    info["recipe_defaults"] = RECIPE
    info["note"] = args.note
    info["trained_on"] = (f"procedural motion library only (rangebench.bodies.motions, variety=True), "
                          f"{len(CLASSES)} classes incl. none; no real motion")
    info["git_revision"] = git_revision()
    info["logit_bias"] = bias
    save_checkpoint(out, net, classes=CLASSES, hparams=info["hparams"], training=info, abstain=abstain,
                    logit_bias=meta["logit_bias"])
    load_classifier(out)
    report["training"] = {k: v for k, v in info.items() if k != "history"}
    report["history"] = info["history"]
    report["seconds_total"] = time.perf_counter() - t0
    write_json_atomic(out.with_suffix(".json"), report)
    for lv, m in report["by_level"].items():
        logging.info("held-out %-9s accuracy %.3f macro-F1 %.3f c10 %.2f (n=%d)", lv, m["accuracy"], m["macro_f1"],
                     m["c10_mean"], m["n"])
    logging.info("wrote %s (%.2f MB) in %.0f s", out, out.stat().st_size / 1e6, report["seconds_total"])


if __name__ == "__main__":
    from rangebench.env import configure

    configure()  # offline / headless settings (import rangebench sets none)
    main()
