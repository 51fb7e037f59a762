#!/usr/bin/env python
"""Train for the gap between procedural and real motion, and measure it leave-one-source-out.

    # a model from scratch on the procedural library with domain augmentation
    .venv/bin/python scripts/train_intent_real.py base --model stgcn --out /tmp/stgcn_base.pt
    # leave-one-source-out: per real group, fine-tune on procedural replay + the other groups'
    # real clips, then read the held-out group's clip-views; finally fine-tune on every group
    .venv/bin/python scripts/train_intent_real.py loso --init rangebench/data/intent/cnn_lstm.pt \\
        --out /tmp/cnn_lstm_real.pt --json /tmp/cnn_lstm_loso.json

Real clips: the ``clips.json`` folders under ``avatars/motions/`` (``rangebench.intent.real``).
Fine-tuning data per fold: ``--replay-motions`` procedural motions per class (train split,
seed 3: neither the shipped model's seed-0 motions, nor validation seed 9, nor the test
split) with domain augmentation (``data.domain_augment``), plus random drone views of the
training groups' real spans (``--real-views`` per second of capture, also augmented). The
held-out group is never in a fold's training data. Each fold model gets its own ``none``
logit offset and abstain rule, chosen on procedural validation windows exactly as
``scripts/train_intent.py`` chooses them (no real data in that choice). ``--no-real`` fine-
tunes on the augmented procedural replay only (no real clip in training: every group is
then an unseen test). Reported per group: walkers read as ``none`` or abstained, signallers
read as an intent, signallers right, and c10 of right vs wrong windows (12 m altitude, 15
and 30 m ground range, as ``eval`` applies the model and its rule).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from rangebench.types import CLASSES  # noqa: E402

REAL_FOLDERS = [ROOT / "avatars" / "motions" / d for d in
                ("cmu-bvh11", "cmu-fairmotion", "cmu-rgbdacquisition", "cmu-bvhparse", "cmu-salsa")]
REPLAY_SEED = 3
BIAS_GRID = tuple(round(-3.0 + 0.1 * i, 1) for i in range(71))  # -3.0 .. 4.0: a fine-tuned model may lean to none
VAL = {"seed": 9, "n_motions_per_class": 15, "views_per_motion": 3}
log = logging.getLogger("train_intent_real")


def data_config(n_motions: int, views: int, augment: bool = True):
    from rangebench.intent.data import DataConfig

    return DataConfig(n_motions_per_class=n_motions, views_per_motion=views, keypoints="mixed", classes=CLASSES,
                      variety=True, definition_jitter=True, none_view_factor=2, augment=augment)


def validation_sets() -> dict:
    """Procedural validation windows (train split seed 9): clean (the none offset) and
    detector-level (the abstain rule), as scripts/train_intent.py uses."""
    from rangebench.intent.data import make_windows

    cfg = data_config(VAL["n_motions_per_class"], VAL["views_per_motion"], augment=False)
    return {"clean": make_windows("train", VAL["seed"], cfg, level=0.0),
            "detector": make_windows("train", VAL["seed"], cfg, level=1.0)}


def with_rules(net, val: dict, training: dict):
    """An ``IntentClassifier`` with its none offset and abstain rule chosen on ``val``."""
    from rangebench.intent.classifier import IntentClassifier
    from rangebench.intent.train import choose_abstain_rule, choose_none_bias, evaluate_windows

    meta = {"classes": CLASSES, "window": net.window, "horizon": net.horizon, "model": net.name,
            "training": training}
    m = evaluate_windows(IntentClassifier(net, meta), val["clean"])
    bias = choose_none_bias(m["_probs"], val["clean"].label, CLASSES, grid=BIAS_GRID)
    meta["logit_bias"] = {"none": bias["none"]}
    clf = IntentClassifier(net, meta)
    m = evaluate_windows(clf, val["detector"])
    rule = choose_abstain_rule(m["_pred"], val["detector"].label, m["_pmax"], m["_c10"], min_coverage=0.7)
    clf.meta["abstain"] = {**rule, "chosen_on": f"procedural validation windows: train split seed {VAL['seed']}, "
                                                f"{len(val['detector'])} windows, corruption level 1.0"}
    clf.meta["logit_bias_choice"] = bias
    return clf


def fine_tune(init: dict, model: str, hparams: dict, windows, epochs: int, lr: float, seed: int):
    from rangebench.intent.train import TrainConfig, train_model

    tcfg = TrainConfig(model=model, epochs=epochs, batch_size=32, lr=lr, seed=seed, threads=1)
    return train_model(windows.tensors(), tcfg, n_classes=len(CLASSES), hparams=hparams, init_state=init)


def concat(sets):
    from rangebench.intent.data import WindowSet

    sets = [s for s in sets if s is not None and len(s)]
    keys = ("obs_xy", "obs_conf", "fut_xy", "fut_valid", "label", "motion_seed", "level", "person_height_px",
            "slant_range_m")
    import numpy as np

    return WindowSet(*(np.concatenate([getattr(s, k) for s in sets]) for k in keys), classes=tuple(CLASSES))


def load_init(path: Path):
    import torch

    ck = torch.load(path, map_location="cpu", weights_only=True)
    return ck["model"], ck["hparams"], ck["state_dict"]


def cmd_base(args) -> None:
    """A model from scratch on the augmented procedural library."""
    from rangebench.intent.classifier import save_checkpoint
    from rangebench.intent.data import make_windows
    from rangebench.intent.models import DEFAULT_HPARAMS
    from rangebench.intent.train import TrainConfig, train_model

    t0 = time.perf_counter()
    cfg = data_config(args.n_motions, args.views, augment=not args.no_augment)
    ws = make_windows("train", 0, cfg)
    tcfg = TrainConfig(model=args.model, epochs=args.epochs, batch_size=32, lr=args.lr, seed=0, threads=1)
    net, hist = train_model(ws.tensors(), tcfg, n_classes=len(CLASSES))
    info = {"recipe": "scripts/train_intent_real.py base " + " ".join(sys.argv[2:]), "data": cfg.to_dict(),
            "train": tcfg.to_dict(), "n_windows": len(ws), "history": hist,
            "hparams": DEFAULT_HPARAMS[args.model], "seconds": time.perf_counter() - t0,
            "trained_on": "procedural motion library (variety=True) with domain augmentation; no real motion"}
    save_checkpoint(args.out, net, classes=CLASSES, hparams=DEFAULT_HPARAMS[args.model], training=info)
    log.info("wrote %s (%d windows, %.0f s)", args.out, len(ws), time.perf_counter() - t0)


def fold_rows(clf, clips):
    from rangebench.intent.real import clip_view_rows

    return clip_view_rows(clf, clips)


def cmd_loso(args) -> None:
    """Leave-one-group-out fine-tuning and the final all-groups model."""
    from rangebench.intent.data import make_windows
    from rangebench.intent.real import groups_of, load_real_clips, real_windows, summarise, summarise_by_group
    from rangebench.runio import write_json_atomic

    t0 = time.perf_counter()
    if args.out and Path(args.json).resolve() == args.out.with_suffix(".json").resolve():
        raise SystemExit(f"--json {args.json}: that is where the training record of --out goes; name another file")
    model, hparams, init = load_init(args.init)
    keypoints = _keypoint_source(args.keypoint_cache)
    clips = load_real_clips(REAL_FOLDERS, keypoints) if keypoints else load_real_clips(REAL_FOLDERS)
    groups = groups_of(clips)
    cfg = data_config(args.replay_motions, args.views)
    replay = make_windows("train", REPLAY_SEED, cfg)
    val = validation_sets()
    log.info("replay %d windows, validation %d + %d, %d real clips in %d groups (%.0f s)", len(replay),
             len(val["clean"]), len(val["detector"]), len(clips), len(groups), time.perf_counter() - t0)
    out = {"init": str(args.init), "model": model, "epochs": args.epochs, "lr": args.lr,
           "replay_windows": len(replay), "real_views_per_second": args.real_views, "no_real": args.no_real,
           "folds": {}}
    folds = [] if args.no_real or args.final_only else groups
    all_rows = []
    for g in folds:
        train_clips = [c for c in clips if c.group != g]
        real = real_windows(train_clips, 1, cfg, views_per_second=args.real_views)
        net, hist = fine_tune(init, model, hparams, concat([replay, real]), args.epochs, args.lr, seed=0)
        clf = with_rules(net, val, {"data": cfg.to_dict()})
        rows = fold_rows(clf, [c for c in clips if c.group == g])
        all_rows += rows
        out["folds"][g] = {"n_real_windows": len(real), "summary": summarise(rows),
                           "abstain": clf.meta["abstain"], "logit_bias": clf.meta["logit_bias"], "rows": rows}
        s = out["folds"][g]["summary"]
        log.info("fold %s: walkers none/abstained %s, signallers intent %s right %s (%.0f s)", g,
                 _kn(s["walkers_none_or_abstained"]), _kn(s["signallers_read_as_intent"]),
                 _kn(s["signallers_right"]), time.perf_counter() - t0)
    if all_rows:
        out["loso"] = summarise_by_group(all_rows)
    # the final model: every group (or none with --no-real)
    real = None if args.no_real else real_windows(clips, 1, cfg, views_per_second=args.real_views)
    net, hist = fine_tune(init, model, hparams, concat([replay, real]), args.epochs, args.lr, seed=0)
    training = {"data": cfg.to_dict(), "history": hist, "n_real_windows": 0 if real is None else len(real),
                "n_replay_windows": len(replay)}
    clf = with_rules(net, val, training)
    out["final"] = {"on_all_groups_seen_in_training": summarise_by_group(fold_rows(clf, clips)),
                    "abstain": clf.meta["abstain"], "logit_bias": clf.meta["logit_bias"]}
    report = _save_final(args, clf, net, hparams, training, out) if args.out else None
    out["seconds"] = time.perf_counter() - t0
    write_json_atomic(args.json, out)
    if report is not None:  # the training record next to the checkpoint, as scripts/train_intent.py writes it
        report["training"] = {k: v for k, v in training.items() if k != "history"}
        report["history"] = training["history"]
        report["real_motion"] = {k: out[k] for k in ("loso", "final") if k in out}
        report["real_motion"]["note"] = ("loso: each group read by a model fine-tuned without it; final: the saved "
                                         "model on clips it was trained on (not a test)")
        report["seconds_total"] = out["seconds"]
        write_json_atomic(args.out.with_suffix(".json"), report)
    log.info("wrote %s (%.0f s)", args.json, out["seconds"])


def _kn(r: dict) -> str:
    return f"{r['k']}/{r['n']}"


def _keypoint_source(cache):
    """Keypoints from a folder of ``<trial>.npz`` (``kp`` arrays) instead of importing."""
    if not cache:
        return None
    import numpy as np

    def cached(path: Path):
        return np.load(Path(cache) / (Path(path).name.split(".")[0] + ".npz"))["kp"]

    return cached


def _save_final(args, clf, net, hparams, training, out) -> None:
    """Save the final model with its rules and its procedural held-out result."""
    from rangebench.intent.classifier import save_checkpoint
    from rangebench.intent.train import evaluate_classifier
    from rangebench.runio import git_revision

    training["variety"] = True
    clf.meta["training"] = {"data": {**training["data"], "variety": True}}
    report = evaluate_classifier(clf, seed=1, n_motions_per_class=20, views_per_motion=3)
    held = {k: report[k] for k in ("seed", "n_windows", "accuracy", "macro_f1", "by_level")}
    held["none_rates"] = report.get("none_rates")
    out["final"]["held_out_procedural"] = held
    training.update({"held_out": held, "recipe": "scripts/train_intent_real.py " + " ".join(sys.argv[1:]),
                     "init": str(args.init), "git_revision": git_revision(),
                     "logit_bias": clf.meta["logit_bias_choice"],
                     "trained_on": ("procedural motion library (variety=True) with domain augmentation, fine-tuned "
                                    "with real CMU motion capture (avatars/motions/cmu-*: "
                                    f"{'no real clips' if args.no_real else 'every clips.json group'})")})
    save_checkpoint(args.out, net, classes=CLASSES, hparams=hparams, training=training,
                    abstain=clf.meta["abstain"], logit_bias=clf.meta["logit_bias"])
    log.info("held-out procedural accuracy %.3f (clean), %s", held["accuracy"],
             {k: round(v["accuracy"], 3) for k, v in held["by_level"].items()})
    return report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("base", help="train from scratch on the augmented procedural library")
    b.add_argument("--model", default="stgcn")
    b.add_argument("--n-motions", type=int, default=120)
    b.add_argument("--views", type=int, default=6)
    b.add_argument("--epochs", type=int, default=10)
    b.add_argument("--lr", type=float, default=2e-3)
    b.add_argument("--no-augment", action="store_true")
    b.add_argument("--out", type=Path, required=True)
    lo = sub.add_parser("loso", help="leave-one-source-out fine-tuning with real clips")
    lo.add_argument("--init", type=Path, required=True, help="checkpoint to fine-tune")
    lo.add_argument("--epochs", type=int, default=3)
    lo.add_argument("--lr", type=float, default=3e-4)
    lo.add_argument("--replay-motions", type=int, default=100)
    lo.add_argument("--views", type=int, default=4)
    lo.add_argument("--real-views", type=float, default=1.5, help="drone views per second of real capture")
    lo.add_argument("--no-real", action="store_true", help="fine-tune on augmented procedural replay only")
    lo.add_argument("--final-only", action="store_true", help="skip the folds")
    lo.add_argument("--keypoint-cache", default=None,
                    help="read each clip's 3-D keypoints from DIR/<trial>.npz (array kp) instead of importing it")
    lo.add_argument("--out", type=Path, default=None, help="save the final model here")
    lo.add_argument("--json", type=Path, required=True)
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    {"base": cmd_base, "loso": cmd_loso}[args.cmd](args)


if __name__ == "__main__":
    main()
