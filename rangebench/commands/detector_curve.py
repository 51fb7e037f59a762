"""`rangebench detector-curve`: a pose model's detection probability vs person pixel height."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from rangebench.commands._common import JSON_OPTION, emit, out_console


def register(app: typer.Typer) -> None:
    from rangebench.detect.backend import DetectorConfig

    D = DetectorConfig()

    @app.command("detector-curve")
    def detector_curve_cmd(
        model: str = typer.Option(None, "--model", help="Pose model: .pt, .onnx, OpenVINO folder or far "
                                                        "(default: the shipped COCO yolo11n-pose.pt)."),
        backend: str = typer.Option(D.backend, "--backend", help="torch | onnx | openvino."),
        imgsz: int = typer.Option(D.imgsz, "--imgsz", help="Model input size (the curve is at 1x of it)."),
        scene: str = typer.Option("park", "--scene", help="Scene whose rendered ground the avatars stand on."),
        n_heights: int = typer.Option(20, "--heights", min=4, help="Person heights from --min-px to --max-px."),
        min_px: float = typer.Option(15.0, "--min-px", help="Smallest person height (px)."),
        max_px: float = typer.Option(350.0, "--max-px", help="Largest person height (px)."),
        bodies: str = typer.Option("anny,mannequin", "--bodies", help="Comma-separated bodies."),
        intents: str = typer.Option("come to me,go away,dancing", "--intents", help="Comma-separated intents."),
        yaws: str = typer.Option("0,90,200", "--yaws", help="Comma-separated yaws (deg)."),
        seed: int = typer.Option(0, "--seed", help="Seed of motions, frames and backgrounds."),
        cutouts: str = typer.Option("real", "--cutouts", help="Person cutouts measured as a second kind of "
                                                              "sample: real (the shipped real people) | any | none."),
        cutout_repeats: int = typer.Option(3, "--cutout-repeats", min=1, help="Placements per cutout and height."),
        also_model: Optional[List[str]] = typer.Option(None, "--also-model", help="Another model measured on the "
                                                        "same samples (repeatable; 'default' = the COCO model); "
                                                        "all curves go into one figure."),
        out: Path = typer.Option(None, "--out", help="Folder for detector_curve.json + .png "
                                                     "(default: runs/detector_curve_<model hash>)."),
        as_json: bool = JSON_OPTION,
    ):
        """Render avatars (and paste the real-person cutouts) at 15-350 px on the scene's ground,
        run the model(s) at 1x on the same images, fit detection probability vs pixel height;
        write a plot, the JSON curve and the reliable band that
        `--tiling adaptive` reads (stored by model hash in the cache)."""
        from rangebench.detect import load_detector
        from rangebench.detect.curve import write_curve
        from rangebench.evaluate.detector_curve import curve_figure, curves_figure, detector_curves, load_cutouts
        from rangebench.runio import runs_root

        models = [model] + [None if m == "default" else m for m in (also_model or [])]
        dets = [load_detector(DetectorConfig(model=m, backend=backend, imgsz=imgsz)) for m in models]
        b = [s.strip() for s in bodies.split(",") if s.strip()]
        i = [s.strip() for s in intents.split(",") if s.strip()]
        y = [float(s) for s in yaws.split(",") if s.strip()]
        docs = detector_curves(dets, scene=scene, n_heights=n_heights, min_px=min_px, max_px=max_px, bodies=b,
                               intents=i, yaws_deg=y, seed=seed, cutouts=load_cutouts(cutouts),
                               cutout_repeats=cutout_repeats)
        doc = docs[0]
        folder = out or runs_root() / f"detector_curve_{doc['model_sha256'][:16]}"
        folder.mkdir(parents=True, exist_ok=True)
        cached = write_curve(doc)  # only the --model curve is cached for adaptive tiling; --also-model: folder only
        write_curve(doc, folder / "detector_curve.json")
        png = curve_figure(doc, folder / "detector_curve.png")
        r = {"model": doc["model"], "model_sha256": doc["model_sha256"], "conf": doc["conf"],
             "n_samples": doc["n_samples"],
             "fit": doc["fit"], "reliable_band": doc["reliable_band"], "json": str(folder / "detector_curve.json"),
             "figure": str(png), "cached_for_adaptive_tiling": str(cached),
             "kinds": {d["model"] + " | " + k: v["fit"] for d in docs for k, v in d["kinds"].items()},
             "confs": {d["model"]: d["conf"] for d in docs}}
        if len(docs) > 1:
            for d in docs[1:]:
                write_curve(d, folder / f"detector_curve_{d['model_sha256'][:16]}.json")
            r["comparison_figure"] = str(curves_figure(docs, folder / "detector_curves.png"))

        def show(r):
            band, fit = r["reliable_band"], r["fit"]
            out_console.print(f"{r['model']} (conf {r['conf']:g}): p(detect) = 0.5 at {fit['h50_px']:.0f} px; "
                              f"reliable (p >= {band['p_reliable']:g}) from {band['lo_px']:.0f} px; "
                              f"{r['n_samples']} samples")
            for name, kind_fit in r["kinds"].items():
                conf = r["confs"][name.split(" | ")[0]]
                text = (f"p = 0.5 at {kind_fit['h50_px']:.0f} px, 0.9 at {kind_fit['h90_px']:.0f} px" if kind_fit
                        else "no fit (all hits or all misses)")
                out_console.print(f"  {name} (conf {conf:g}): {text}")
            out_console.print(f"wrote {r['json']}, {r['figure']} "
                              f"(adaptive tiling reads {r['cached_for_adaptive_tiling']})")
            if r.get("comparison_figure"):
                out_console.print(f"all curves in one figure: {r['comparison_figure']}")

        emit(r, as_json, show)
