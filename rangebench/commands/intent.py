"""`rangebench intent train|eval`: the dual-task intent classifiers."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.table import Table

from rangebench import progress
from rangebench.commands._common import JSON_OPTION, emit, out_console
from rangebench.errors import RangebenchError

sub = typer.Typer(help="Train and evaluate the dual-task intent classifiers (classify + forecast, c10).",
                  no_args_is_help=True)

MODEL_HELP = "cnn_lstm (default, the shipped one), lstm, transformer or mlp."


class _Bars:
    """One progress task per label (``rangebench.progress``), closed when it is complete or at exit."""

    def __init__(self):
        self.tasks, self.done = {}, {}

    def __call__(self, label: str, done: int, total: int, unit: str = "windows") -> None:
        if label not in self.tasks:
            self.tasks[label], self.done[label] = progress.start(label, total, unit=unit), 0
        t = self.tasks[label]
        t.advance(done - self.done[label])
        self.done[label] = done
        if done >= total:
            t.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for t in self.tasks.values():
            t.close()
        return False


@sub.command("train")
def train_cmd(
    model: str = typer.Option("cnn_lstm", "--model", help=MODEL_HELP),
    epochs: int = typer.Option(12, "--epochs", min=1, help="Training epochs."),
    out: Path = typer.Option(None, "--out", help="Checkpoint path [default: runs/intent/<model>-seed<S>.pt]."),
    seed: int = typer.Option(0, "--seed", help="Training seed (motions, cameras, corruption, weights)."),
    n_motions: int = typer.Option(60, "--n-motions", min=1, help="Motions per intent in the training set."),
    views: int = typer.Option(6, "--views", min=1, help="Random drone views per motion."),
    lr: float = typer.Option(2e-3, "--lr", help="Adam learning rate."),
    batch_size: int = typer.Option(32, "--batch-size", min=1),
    eval_seed: int = typer.Option(1, "--eval-seed", help="Held-out set seed for the report."),
    eval_motions: int = typer.Option(10, "--eval-motions", min=1, help="Held-out motions per intent."),
    as_json: bool = JSON_OPTION,
):
    """Train one model on synthetic drone-view windows (the ten intents and none), save it,
    report held-out metrics. The shipped model's recipe (with its abstain rule and none offset) is
    scripts/train_intent.py."""
    from rangebench.intent.classifier import IntentClassifier, load_classifier, save_checkpoint
    from rangebench.intent.models import MODEL_NAMES
    from rangebench.intent.train import evaluate_classifier, train_recipe
    from rangebench.runio import runs_root
    from rangebench.types import CLASSES

    if model not in MODEL_NAMES:
        raise RangebenchError(f"--model: expected one of {', '.join(MODEL_NAMES)}, got {model!r}")
    out = out or runs_root() / "intent" / f"{model}-seed{seed}.pt"
    with _Bars() as bars:
        def on_data(done: int, total: int) -> None:
            bars("training windows", done, total)
            if done >= total:  # the epochs start now
                bars(f"training {model}", 0, epochs, "epochs")

        net, info = train_recipe(model, epochs=epochs, seed=seed, n_motions_per_class=n_motions,
                                 views_per_motion=views, lr=lr, batch_size=batch_size, classes=CLASSES,
                                 variety=True, definition_jitter=True, on_data=on_data,
                                 on_epoch=lambda e, row: bars(f"training {model}", e, epochs, "epochs"))
        clf = IntentClassifier(net, {"classes": CLASSES, "window": net.window, "horizon": net.horizon,
                                     "model": model, "training": {"data": info["data"]}})
        report = evaluate_classifier(clf, seed=eval_seed, n_motions_per_class=eval_motions, views_per_motion=3,
                                     on_progress=lambda name, d, t: bars(f"held-out windows ({name})", d, t))
    info["held_out"] = {k: report[k] for k in ("seed", "n_windows", "accuracy", "macro_f1", "by_level")}
    info["trained_on"] = (f"procedural motion library only (rangebench.bodies.motions, variety=True), "
                          f"{len(CLASSES)} classes incl. none; no real motion")
    save_checkpoint(out, net, classes=CLASSES, hparams=info["hparams"], training=info)
    load_classifier(out)  # what was written must load
    result = {"checkpoint": str(out), "model": model, "epochs": epochs, "seed": seed,
              "n_train_windows": info["n_windows"], "seconds": info["seconds"],
              "final_epoch": info["history"][-1], "held_out": info["held_out"],
              "size_bytes": out.stat().st_size}

    def text(r):
        ho = r["held_out"]
        out_console.print(f"saved {r['checkpoint']} ({r['size_bytes'] / 1e6:.2f} MB), {r['n_train_windows']} "
                          f"training windows, {r['seconds']['train']:.0f} s")
        for lv, m in ho["by_level"].items():
            out_console.print(f"  held-out {lv:9s} accuracy {m['accuracy']:.3f}  macro-F1 {m['macro_f1']:.3f}  "
                              f"c10 {m['c10_mean']:.2f}")
    emit(result, as_json, text)


@sub.command("eval")
def eval_cmd(
    checkpoint: Path = typer.Argument(None, help="Checkpoint [default: the shipped "
                                                 "rangebench/data/intent/cnn_lstm.pt]."),
    seed: int = typer.Option(1, "--seed", help="Held-out set seed (test-split motions; never the training ones)."),
    n_motions: int = typer.Option(20, "--n-motions", min=1, help="Held-out motions per intent."),
    views: int = typer.Option(3, "--views", min=1, help="Drone views per motion."),
    keypoints: str = typer.Option("mixed", "--keypoints", help="3-D keypoint definition of the held-out motions: "
                                                              "fk, anny (the body's regressor) or mixed (half each)."),
    out: Path = typer.Option(None, "--out", help="Folder for confusion PNGs and report.json "
                                                 "[default: runs/intent-eval/<model>-seed<S>]."),
    as_json: bool = JSON_OPTION,
):
    """Held-out accuracy, macro-F1, per-class recall, confusion matrix, c10 selective prediction."""
    from rangebench.intent.classifier import load_classifier
    from rangebench.intent.data import KEYPOINT_SOURCES
    from rangebench.intent.train import evaluate_classifier, save_confusion_png

    if keypoints not in KEYPOINT_SOURCES:
        raise RangebenchError(f"--keypoints: expected one of {', '.join(KEYPOINT_SOURCES)}, got {keypoints!r}")
    from rangebench.runio import runs_root, write_json_atomic

    clf = load_classifier(checkpoint)
    out = out or runs_root() / "intent-eval" / f"{Path(clf.path).stem}-seed{seed}"
    with _Bars() as bars:
        report = evaluate_classifier(clf, seed=seed, n_motions_per_class=n_motions, views_per_motion=views,
                                     keypoints=keypoints,
                                     on_progress=lambda name, d, t: bars(f"held-out windows ({name})", d, t))
    pngs = {}
    for lv, cm in report["confusion_by_level"].items():
        if lv in ("clean", "detector"):
            p = out / f"confusion_{lv}.png"
            m = report["by_level"][lv]
            save_confusion_png(p, cm, clf.classes, f"{clf.model_name} held-out seed {seed}, {lv}: "
                                                   f"acc {m['accuracy']:.3f}, macro-F1 {m['macro_f1']:.3f}")
            pngs[lv] = str(p)
    from rangebench.intent.classifier import classifier_caption

    desc = clf.describe()
    report.update(checkpoint=clf.path, model=clf.model_name, confusion_png=pngs.get("clean"), figures=pngs,
                  classifier={**desc, "caption": classifier_caption(desc)})
    write_json_atomic(out / "report.json", report)
    report["report_json"] = str(out / "report.json")

    emit(report, as_json, _print_eval)


def _print_eval(r: dict) -> None:
    """The tables shown without --json."""
    out_console.print(f"{r['classifier']['caption']}")
    out_console.print(f"{r['checkpoint']}: held-out synthetic windows (test-split procedural motions"
                      f"{', variety' if r.get('variety') else ''}), seed {r['seed']}, {r['n_windows']} windows, "
                      f"{r['keypoints']} keypoints")
    fmt = lambda v, d=3: "-" if v is None else f"{v:.{d}f}"  # noqa: E731
    cols = ["level", "windows", "accuracy", "macro-F1", "c10 mean"]
    nr, ab = r.get("none_rates") or {}, r.get("abstain") or {}
    if nr:
        cols += ["none recall", "signalling -> none"]
    if ab:
        cols += ["answered", "acc answered"]
    t = Table(*cols)
    for lv, m in r["by_level"].items():
        row = [lv, str(m["n"]), fmt(m["accuracy"]), fmt(m["macro_f1"]), fmt(m["c10_mean"], 2)]
        if nr:
            row += [fmt(nr[lv]["none_recall"]), fmt(nr[lv]["signalling_called_none"])]
        if ab:
            row += [fmt(ab[lv]["coverage"], 2), fmt(ab[lv]["accuracy_answered"])]
        t.add_row(*row)
    out_console.print(t)
    if ab:
        from rangebench.intent.classifier import rule_text

        rule = ab["rule"]
        out_console.print(f"abstain rule: a window is not answered when {rule_text(rule)} "
                          f"(chosen on {rule.get('chosen_on', 'validation data')})")
    rc = r["risk_coverage"]
    t = Table("coverage", "acc (by probability)", "acc (by c10)", title=f"risk-coverage, {rc['level']} level")
    byc = (rc["by_c10"] or {}).get("points") or [None] * len(rc["by_probability"]["points"])
    for p, q in zip(rc["by_probability"]["points"], byc):
        t.add_row(f"{p['coverage']:.2f}", fmt(p["accuracy"]),
                  "-" if q is None else f"{q['accuracy']:.3f} (cov {q['coverage']:.2f})")
    out_console.print(t)
    t = Table("person height px", "windows", "accuracy (detector level)")
    for row in r["by_height_px"]:
        lo, hi = row["height_px"]
        t.add_row(f"{lo}-{hi if hi is not None else ''}", str(row["n"]),
                  "-" if row["accuracy"] is None else f"{row['accuracy']:.3f}")
    out_console.print(t)
    sel = (r["rollout"]["selective"] or {}).get("0.8")
    if sel:
        acc = "-" if sel["accuracy"] is None else f"{sel['accuracy']:.3f}"
        out_console.print(f"c10 >= 0.8: accuracy {acc} at coverage {sel['coverage']:.2f} (detector level)")
    out_console.print(f"confusion matrix: {r['confusion_png']}; report: {r['report_json']}")


def register(app: typer.Typer) -> None:
    app.add_typer(sub, name="intent")
