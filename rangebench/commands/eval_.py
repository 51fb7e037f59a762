"""`rangebench eval`: detection / keypoint / intent performance by distance for a run folder."""

from __future__ import annotations

import math
from pathlib import Path

import typer
from rich import box
from rich.table import Table

from rangebench.commands._common import JSON_OPTION, emit, out_console
from rangebench.commands._workers import DEVICE_OPTION, RAY_OPTION, WORKERS_OPTION, detector_device, workers_from_cli
from rangebench.errors import RangebenchError
from rangebench.evaluate.metrics import signalling_lines


def _f(v, digits=2, unit=""):
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}{unit}"


def _ci(e, key, digits=2):
    """``"0.94 [0.88, 0.99]"``; the value alone where there is no interval."""
    v, ci = e.get(key), e.get(f"{key}_ci") or [None, None]
    if _f(v) == "—":
        return "—"
    if _f(ci[0]) == "—":
        return _f(v, digits)
    return f"{_f(v, digits)} [{_f(ci[0], digits)}, {_f(ci[1], digits)}]"


def _intent_cell(e: dict) -> str:
    """Accuracy over the answered characters, with answered / n scored (answered + abstained)."""
    n_ans, n_ab = e.get("n_intent", 0), e.get("n_intent_abstained", 0)
    if not n_ans + n_ab:
        return "—"
    return f"{_f(e['intent_accuracy'])} ({n_ans}/{n_ans + n_ab})"


def _intent_lines(r: dict) -> list[str]:
    """The intent classifier's caption and how many characters it answered."""
    from rangebench.evaluate.metrics import intent_coverage_line

    ic = r.get("intent_classifier")
    if not ic:
        return []
    cover = intent_coverage_line(r["summary"]["series"], ic.get("abstain"))
    return [f"intent classifier: {ic['caption']}"] + ([f"intent: {cover}"] if cover else [])


def print_result(r: dict) -> None:
    """The rich tables shown without ``--json``."""
    c = out_console
    cached = " (cached detections reused)" if r["detections_cached"] else ""
    tiling = r.get("tiling") or {"mode": "uniform"}
    tiles = f"tiles {r['tile_px']}/{r['overlap_px']} px" if tiling["mode"] == "uniform" else \
        f"adaptive tiles ({tiling['config']['goal']} goal, {tiling['mean_tiles_per_frame']} tiles/frame)"
    c.print(f"[bold]{r['run']}[/]  {r['protocol']}  {Path(r['model']).name} ({r['backend']}, "
            f"{r.get('precision', 'auto')}, conf {r.get('conf', 0.25):g}), {tiles} "
            f"@ imgsz {r['imgsz']}, {r['stride_note']}{cached}")
    c.print(f"{r['n_frames_evaluated']} frames, {r['n_detections']} detections, {r['n_characters']} "
            f"character-sequences; intent: {r['intent']}")
    for line in _intent_lines(r):
        c.print(line, highlight=False)
    if not r["n_characters"]:
        c.print("[yellow]no ground-truth characters in the evaluated frames: nothing to bin[/]")
    for t in bin_tables(r["bins"]):
        c.print(t)
    rescue = signalling_tables(r["bins"], r["summary"]["series"])
    if rescue:
        c.print(SIGNALLING_HEAD, highlight=False, markup=False)
    for t in rescue:
        c.print(t)
    for line in signalling_lines(r["summary"]["series"]):
        c.print(line, highlight=False, markup=False)
    for line in range_lines(r["summary"]["series"]) + difference_lines(r["summary"]):
        c.print(line, highlight=False, markup=False, soft_wrap=True)
    if r.get("unmatched"):
        c.print(unmatched_table(r["unmatched"]))
    c.print(f"outputs in {r['run']}: {', '.join(r['outputs'])}  ({r['timings']['total_s']:.1f} s)")
    c.print()
    for line in closing_lines(r):
        c.print(line, highlight=False, markup=False, soft_wrap=True)


def bin_tables(bins: list[dict]) -> list[Table]:
    """One table per series (so that the rows fit an 80-column log without cutting a
    number): n, detection rate and keypoints with their 95% intervals, OKS AP, intent;
    a bin of fewer than 3 characters is starred and has no interval."""
    tables = []
    for s in dict.fromkeys(e["series"] for e in bins):
        rows = [e for e in bins if e["series"] == s and e["n_characters"]]
        t = Table(title=f"{s}: by distance bin (95% intervals, characters resampled)", title_justify="left",
                  box=box.SIMPLE_HEAD, pad_edge=False)
        for col in ("bin m", "n", "detection rate", "kpts > 0.5", "OKS AP", "intent"):
            t.add_column(col, justify="right", no_wrap=True)
        for e in rows:
            t.add_row(e["bin"], f"{e['n_characters']}{'*' if e.get('few_characters') else ''}",
                      _ci(e, "detection_rate"), _ci(e, "visible_keypoints", 1), _f(e["oks_ap"], 3), _intent_cell(e))
        t.caption = "intent: accuracy (answered / scored)" + (
            "; * fewer than 3 characters: no interval" if any(e.get("few_characters") for e in rows) else "")
        t.caption_justify = "left"
        tables.append(t)
    return tables


def _rate_cell(e: dict, rate: str, k: str, n: str, few: str) -> str:
    """``"0.60 [0.23, 0.88] 3/5"``; starred without an interval for 1-2 characters."""
    if not e.get(n):
        return "—"
    return f"{_ci(e, rate)} {e[k]}/{e[n]}{'*' if e.get(few) else ''}"


SIGNALLING_HEAD = ("The rescue question: signallers (true intent one of the ten) read as signalling, i.e. "
                   "answered with any intent but none (an abstention is a miss); non-signallers (true intent none, "
                   "place --with-none) read as signalling (false signals).")


def signalling_tables(bins: list[dict], series: dict) -> list[Table]:
    """Per series that the intent classifier read, the rescue question by distance bin:
    signallers read as signalling (signal detection rate) and non-signallers read as
    signalling (false-signal rate; the column is left out, with the reason, for a series
    without ``none`` characters)."""
    tables = []
    for s in dict.fromkeys(e["series"] for e in bins):
        rows = [e for e in bins if e["series"] == s and (e.get("n_signallers") or e.get("n_nonsignallers"))]
        if not rows:
            continue
        sig = (series.get(s) or {}).get("signalling") or {}
        with_none = bool(sig.get("n_nonsignallers"))
        title = f"{s}: read as signalling, by bin (95% intervals)"
        t = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False, min_width=len(title))
        cols = ("bin m", "signallers", "non-signallers")[:3 if with_none else 2]
        for col in cols:
            t.add_column(col, justify="right", no_wrap=True)
        for e in rows:
            cells = [e["bin"], _rate_cell(e, "signal_detection_rate", "n_signal_detected", "n_signallers",
                                          "few_signallers")]
            if with_none:
                cells.append(_rate_cell(e, "false_signal_rate", "n_false_signals", "n_nonsignallers",
                                        "few_nonsignallers"))
            t.add_row(*cells)
        notes = []  # a series without non-signallers: signalling_lines says why
        if any(e.get("few_signallers") or e.get("few_nonsignallers") for e in rows):
            notes.append("* fewer than 3 characters: no interval")
        t.caption = "; ".join(notes) or None
        t.caption_justify = "left"
        tables.append(t)
    return tables


def range_lines(series: dict) -> list[str]:
    """Per series the fitted D50 and D90 with their intervals (or why the data cannot
    place them), the keypoint range, and how many sequences would narrow the D50 to
    +-5 m when a series has fewer than 20 characters."""
    from rangebench.evaluate.metrics import range_text

    lines = ["Ranges from a logistic fit of detection vs log range (95% intervals, characters resampled):"]
    for s, v in series.items():
        lines.append(f"  {s}: {range_text(v, 'd50')}; {range_text(v, 'd90')}")
        k8 = v.get("k8_m")
        lines.append(f"  {s}: >= 8 of 17 keypoints in half the frames out to "
                     + (f"{k8:.0f} m [{v['k8_ci_m'][0]:.0f}, {v['k8_ci_m'][1]:.0f}]" if k8 is not None
                        else f"a range not placed ({v.get('k8_note')})"))
        h50 = v.get("h50_px")
        if h50 is not None:
            lines.append(f"  {s}: detection 0.5 at a person height of {h50:.0f} px "
                         f"[{v['h50_ci_px'][0]:.0f}, {v['h50_ci_px'][1]:.0f}] (the number that transfers between cameras)")
        br = v.get("d50_bracket_m") or [None, None]
        if v.get("d50_m") is None and None not in br:
            lines.append(f"  {s}: more characters between {br[0]:.0f} and {br[1]:.0f} m would place its D50: "
                         f"rangebench study, or place --range-m {max(br[0] * 0.8, 0):.0f},{br[1] * 1.2:.0f}")
        n, more = (v.get("fit") or {}).get("n_characters", 0), v.get("sequences_for_5m")
        if n < 20 and more is not None and v.get("d50_ci_m", [None])[0] is not None:
            half = (v["d50_ci_m"][1] - v["d50_ci_m"][0]) / 2
            lines.append(f"  {s}: {n} characters give +-{half:.0f} m; about {more} sequences in all would give "
                         f"+-5 m (half-width taken as 1/sqrt(characters))")
    return lines


def difference_lines(summary: dict) -> list[str]:
    """``"  D50 real cutout - avatar: -4 m [-15, +6] (unpaired: different characters)"``."""
    lines = []
    for d in summary.get("series_differences", []):
        head = f"  D50 {d['b']} - {d['a']}: "
        if d["d50_diff_m"] is None:
            lines.append(head + f"not placed ({d['note']})")
        else:
            lo, hi = d["d50_diff_ci_m"]
            lines.append(head + f"{d['d50_diff_m']:+.0f} m [{lo:+.0f}, {hi:+.0f}] (unpaired: different characters)")
    return lines


def _bin_at(bins: list[dict], series: str, range_m: float) -> dict | None:
    return next((e for e in bins if e["series"] == series and e["lo_m"] <= range_m
                 and (e["hi_m"] is None or range_m < e["hi_m"])), None)


def closing_lines(r: dict) -> list[str]:
    """The three lines a user wants first: per series the fitted D50 with its interval
    (or why it is not placed), the visible keypoints in the D50's bin, and where the
    figure and the recording are."""
    from rangebench.evaluate.metrics import bracket_text, range_text

    drops, kpts = [], []
    for s, v in r["summary"]["series"].items():
        rng = v.get("d50_m")
        drops.append(f"{s} {range_text(v, 'd50')}" if rng is not None
                     else f"{s} not placed ({bracket_text(v.get('d50_bracket_m'))})")
        e = _bin_at(r["bins"], s, rng) if rng is not None else None
        if e is None:
            kpts.append(f"{s} —")
        elif _f(e["visible_keypoints"]) == "—":
            kpts.append(f"{s} none detected ({e['bin']} m bin)")
        else:
            kpts.append(f"{s} {_f(e['visible_keypoints'], 1)} of 17 ({e['bin']} m bin)")
    run = Path(r["run"])
    files = [f"figure {run / 'figure.png'}"]
    if "run.rrd" in r["outputs"]:
        files.append(f"recording {run / 'run.rrd'} (rangebench view {run})")
    return ["detection rate falls below 0.5: " + "; ".join(drops),
            "keypoints with conf > 0.5 there: " + "; ".join(kpts),
            "; ".join(files)]


def tiling_config(tiling: str, goal: str, max_range_m: float | None):
    """``--tiling`` / ``--adaptive-goal`` / ``--max-range-m`` -> None (uniform) or an
    ``AdaptiveConfig``."""
    from rangebench.detect.adaptive import TILINGS, AdaptiveConfig

    if tiling not in TILINGS:
        raise RangebenchError(f"--tiling: expected uniform or adaptive, got {tiling!r}")
    if tiling == "uniform":
        if max_range_m is not None:
            raise RangebenchError("--max-range-m applies to --tiling adaptive only")
        return None
    return AdaptiveConfig(goal=goal, max_range_m=max_range_m)


def unmatched_table(u: dict) -> Table:
    """Unmatched detections per frame and precision by the range of the detections' foot point."""
    t = Table(title="Unmatched detections (no placed character at IoU >= 0.3), by the range of their foot point",
              title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("bin m", "detections", "matched", "unmatched / frame", "precision"):
        t.add_column(col, justify="right", no_wrap=True)
    for e in u["bins"]:
        if e["n_detections"]:
            t.add_row(e["bin"], str(e["n_detections"]), str(e["n_matched"]), _ci(e, "unmatched_per_frame"),
                      _ci(e, "precision"))
    o = u["overall"]
    t.add_row("all", str(o["n_detections"]), str(o["n_matched"]), _ci(o, "unmatched_per_frame"), _ci(o, "precision"),
              end_section=False, style="bold")
    return t


def register(app: typer.Typer) -> None:
    # The option defaults are the detect module's config defaults (one source of truth).
    from rangebench.detect.backend import DetectorConfig
    from rangebench.detect.tiling import TileConfig

    D, T = DetectorConfig(), TileConfig()

    @app.command("eval")
    def eval_cmd(
        run: Path = typer.Option(None, "--run", help="Run folder (default: the most recent under runs/)."),
        bins: str = typer.Option("10m", "--bins", help="'10m' (10 m bins to 100 m, then 100-120-150-200-open) "
                                                      "or edges such as 0,25,50,100,200."),
        model: str = typer.Option(None, "--model", help="Pose model: .pt, .onnx, OpenVINO folder or far (shipped) "
                                                        "(default: the shipped COCO yolo11n-pose.pt)."),
        backend: str = typer.Option(D.backend, "--backend", help="torch | onnx | openvino (.pt weights are "
                                                                  "exported once and cached)."),
        tile: int = typer.Option(T.tile_px, "--tile", help="Tile side in frame pixels."),
        overlap: int = typer.Option(T.overlap_px, "--overlap", help="Tile overlap in pixels."),
        imgsz: int = typer.Option(D.imgsz, "--imgsz", help="Model input size for tiles (tile < imgsz upsamples)."),
        full_frame: bool = typer.Option(T.full_frame, "--full-frame/--no-full-frame",
                                        help="Add the reduced full-frame pass."),
        tiling: str = typer.Option("uniform", "--tiling", help="uniform (the paper's 640/128 grid) | adaptive "
                                                               "(tile scales per band of rows from each frame's "
                                                               "camera pose; docs/eval.md)."),
        adaptive_goal: str = typer.Option("speed", "--adaptive-goal",
                                          help="With --tiling adaptive: speed (uniform's range, least compute) | "
                                               "range (furthest range at <= 1.2x uniform's model input area, ~1.25x its time)."),
        max_range_m: float = typer.Option(None, "--max-range-m", help="With --tiling adaptive: rows whose ground "
                                                                      "lies beyond this slant range are not swept."),
        precision: str = typer.Option(D.precision, "--precision",
                                      help="auto | f32 | int8 (OpenVINO only; int8 is quantised once on "
                                           "frames of this run's video and cached)."),
        conf: float = typer.Option(None, "--conf", help="Detection score threshold (default: 0.25; a shipped "
                                   "model's own threshold from its training record: far 0.5)."),
        batch: int = typer.Option(D.batch, "--batch", help="Tiles per model call."),
        stride: int = typer.Option(1, "--stride", help="Evaluate every K-th frame (quick CPU runs)."),
        protocol: str = typer.Option(None, "--protocol", help="park | resort (default: the run's manifest)."),
        intent_model: str = typer.Option(None, "--intent-model", help="Intent classifier: a rangebench "
                                         "checkpoint, an .onnx or TorchScript file with a sidecar JSON, or a "
                                         "package.module:factory entry point (docs/intent.md; default: the shipped one)."),
        intent: bool = typer.Option(True, "--intent/--no-intent", help="Classify intent per character."),
        no_rerun: bool = typer.Option(False, "--no-rerun", help="Do not write run.rrd."),
        no_cache: bool = typer.Option(False, "--no-cache", help="Sweep again even if detections.json matches."),
        seed: int = typer.Option(0, "--seed", help="Seed of the bootstrap."),
        workers: int = WORKERS_OPTION, ray: str = RAY_OPTION, device: str = DEVICE_OPTION,
        trust_model_code: bool = typer.Option(False, "--trust-model-code",
                                              help="Load a .pt model even if unpickling it runs code (only for "
                                                   "files you trust; see docs/reliability.md)."),
        as_json: bool = JSON_OPTION,
    ):
        """Match detections to ground truth, bin by distance, write metrics, figure and run.rrd."""
        from rangebench import protocols
        from rangebench.evaluate.pipeline import EvalOptions, run_eval
        from rangebench.runio import latest_run, runs_root

        if run is None:
            run = latest_run()
            if run is None:
                raise RangebenchError(f"no run folder under {runs_root()}: run `rangebench place` first or pass --run DIR")
        try:
            tiles = TileConfig(tile_px=tile, overlap_px=overlap, full_frame=full_frame)
        except ValueError as e:
            raise RangebenchError(f"--tile/--overlap: {e}") from None
        device = detector_device(device, backend, model, ray)  # before any work: no GPU here is one line
        det = DetectorConfig(model=model, backend=backend, imgsz=imgsz, conf=conf, batch=batch,
                             trust_model_code=trust_model_code, precision=precision, device=device)
        opts = EvalOptions(run=Path(run), bins=bins, detector=det, tiles=tiles,
                           tiling=tiling_config(tiling, adaptive_goal, max_range_m), stride=stride, protocol=protocol,
                           intent_model=intent_model, intent=intent, rerun=not no_rerun, seed=seed,
                           reuse_detections=not no_cache, progress=True,
                           workers=workers_from_cli(workers, ray, device))
        from rangebench.runio import disk_full_is_one_line

        with disk_full_is_one_line(run):
            result = run_eval(opts, protocols.get)
        emit(result, as_json, print_result)
