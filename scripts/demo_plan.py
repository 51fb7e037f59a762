#!/usr/bin/env python
"""What `scripts/demo.sh` is about to do, and how long it should take on this machine.

Takes the arguments demo.sh passes to `rangebench place` (--scene, --sequences, --size,
--sequence-length, --characters; others are ignored), then:

- times the detector sweep here: the default model and tiles on a frame of the run's
  size, warm-up first, then frames for ~2 s (at least one) -- the sweep is the part
  whose speed differs most between CPUs (~3x with or without bf16 for OpenVINO);
- takes the footage render and compositing from their CPU seconds per 4K frame
  measured on the reference machine (REFERENCE below), spread over this machine's
  cores: a range between all stages overlapping (cpu / cores) and none (cpu).

    .venv/bin/python scripts/demo_plan.py --sequences 1

The run folder is named by the options (``run_folder``): ``runs/park_seed0`` for the
defaults, ``runs/park_seed0_seq1`` for ``--sequences 1``; when that folder holds a run
of other options the next free one (``_2``, ``_3``, ...), so a demo never ends, after
rendering, on "holds a finished run with other options". ``--run-folder`` prints only
that folder (demo.sh passes it to place and eval as ``--out`` / ``--run``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# CPU seconds per frame (process time, all threads: independent of other users' load)
# at 3840x2160 with 10 characters, from the lead's `place --sequences 2` run of the park
# (/work/runs/park_make.log, manifest.json and the footage's scene.json).
REFERENCE = {"cpu": "Intel Xeon (AVX-512, AMX bf16), 2 cores",
             "render_cpu_s_per_frame": 1.254, "composite_cpu_s_per_frame": 0.386}
REF_PIXELS = 3840 * 2160


def _parse(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="park")
    ap.add_argument("--sequences", type=int, default=None)
    ap.add_argument("--size", default=None)
    ap.add_argument("--sequence-length", type=int, default=None)
    ap.add_argument("--characters", type=int, default=10)
    args, _ = ap.parse_known_args(argv)
    return args


DEFAULT_CHARACTERS = 10


def place_options(place_args: list[str]) -> dict | None:
    """`rangebench place`'s options for demo.sh's arguments, parsed as place parses them
    (None when place would refuse them: it then says why itself)."""
    import typer

    from rangebench.commands.cli import app

    cmd = typer.main.get_command(app).commands["place"]
    try:
        return dict(cmd.make_context("place", ["--scene", "park", *place_args]).params)
    except Exception:  # click's usage errors: place gives the one line
        return None


def _name_suffix(params: dict) -> str:
    """The options that change the run but not place's default folder name, as a suffix."""
    parts = [f"seq{params['sequences']}" if params.get("sequences") is not None else "",
             f"len{params['sequence_length']}" if params.get("sequence_length") is not None else "",
             f"c{params['characters']}" if params.get("characters", DEFAULT_CHARACTERS) != DEFAULT_CHARACTERS else ""]
    return "".join(f"_{p}" for p in parts if p)


def run_folder(place_args: list[str]) -> tuple[Path | None, str]:
    """demo.sh's run folder and why: ``--out`` as given; else place's default name
    (``runs/<scene>_seed<S>[_WxH]``) with ``_seq<N>``, ``_len<L>``, ``_c<K>`` for the
    options given, or the next free one (``_2``, ...) when that holds a run of other
    options. (None, why) when the options do not parse or the scene does not load
    (place then says why, before any work)."""
    from rangebench.commands.place import place_config
    from rangebench.errors import RangebenchError
    from rangebench.place.run import folder_takes
    from rangebench.runio import runs_root
    from rangebench.scenes import load_scene_config

    params = place_options(place_args)
    if params is None:
        return None, "place refuses the options"
    if params.get("out"):
        return Path(params["out"]), "as given (--out)"
    try:
        cfg = place_config(**params)
        base = runs_root() / (cfg.default_run_name(load_scene_config(cfg.scene).name) + _name_suffix(params))
    except RangebenchError as e:
        return None, str(e)
    for k in range(1, 1000):
        folder = base if k == 1 else base.with_name(f"{base.name}_{k}")
        if folder_takes(folder, cfg):
            return folder, ("named by its options" if k == 1 else
                            f"{base} holds another run (other options): the next free folder")
    return None, f"{base}_2 .. _999 all hold other runs"


def sweep_seconds_per_frame(width_px: int, height_px: int, budget_s: float = 2.0) -> dict:
    """The default sweep (model, tiles, full-frame pass) timed here on a noise frame."""
    import numpy as np

    from rangebench.detect import DetectorConfig, TileConfig, load_detector
    from rangebench.detect.sweep import prepare_frame, run_prepared, sweep_plan

    det, tiles = load_detector(DetectorConfig()), TileConfig()
    frame = np.random.default_rng(0).integers(60, 200, (height_px, width_px, 3), dtype=np.uint8)
    run_prepared(det, prepare_frame(det, frame, tiles), tiles)  # warm-up (first call compiles)
    n, t0, cpu0 = 0, time.perf_counter(), time.process_time()
    while n == 0 or time.perf_counter() - t0 < budget_s:
        run_prepared(det, prepare_frame(det, frame, tiles), tiles)
        n += 1
    grid, full = sweep_plan(width_px, height_px, tiles)
    return {"s_per_frame": (time.perf_counter() - t0) / n, "cpu_s_per_frame": (time.process_time() - cpu0) / n,
            "frames_timed": n, "tiles": len(grid), "full_frame": full, "backend": det.cfg.backend}


def _minutes(s: float) -> str:
    return f"{s / 60:.0f} min" if s >= 90 else f"{s:.0f} s"


def _span(lo: float, hi: float) -> str:
    a, b = _minutes(lo), _minutes(hi)
    if a == b:
        return a
    if a.endswith(" min") and b.endswith(" min"):
        return f"{a[:-4]}-{b}"
    return f"{a}-{b}"


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["--run-folder"]:
        folder, _ = run_folder(argv[1:])
        print(folder or "")
        return
    folder, why = run_folder(argv)
    where = f"run folder: {folder} ({why})" if folder else f"run folder: none ({why})"
    args = _parse(argv)
    from rangebench.commands._common import parse_size
    from rangebench.scenes import load_scene_config
    from rangebench.scenes.catalog import is_rendered, scene_folder

    scfg = load_scene_config(args.scene)
    if scfg.kind != "procedural" or scfg.procedural is None or "resort" in scfg.name:
        print(f"demo: rangebench place --scene {args.scene} ..., then rangebench eval --bins 10m "
              f"(no time estimate for this scene); {where}")
        return
    L = args.sequence_length or scfg.sequence_length
    size = parse_size(args.size) if args.size else (scfg.camera.width_px, scfg.camera.height_px)
    frames = args.sequences * L if args.sequences else None
    n = frames or scfg.n_frames
    cached = is_rendered(scene_folder(scfg, size if args.size else None, frames, None))
    cores = max(1, min(os.cpu_count() or 1, 2))  # overlap measured on the 2-core reference only
    scale = size[0] * size[1] / REF_PIXELS

    t0 = time.perf_counter()
    sw = sweep_seconds_per_frame(*size)
    calib_s = time.perf_counter() - t0
    lo = hi = 0.0
    steps = []
    if cached:
        steps.append(f"  1. footage: {n} frames of {scfg.name} at {size[0]}x{size[1]} already rendered (cache)")
    else:
        c = REFERENCE["render_cpu_s_per_frame"] * scale * n
        lo, hi = lo + c / cores, hi + c
        steps.append(f"  1. render the {scfg.name} footage: {n} frames at {size[0]}x{size[1]} (cached afterwards)"
                     f"  ~{_span(c / cores, c)}")
    c = REFERENCE["composite_cpu_s_per_frame"] * scale * args.characters / 10 * n
    lo, hi = lo + c / cores, hi + c
    steps.append(f"  2. place {args.characters} characters per {L}-frame sequence and composite {n} frames"
                 f"  ~{_span(c / cores, c)}")
    # idle: the process's CPU time spread over the cores; now: the wall time measured (others' load included)
    s_idle = min(sw["cpu_s_per_frame"] / (os.cpu_count() or 1), sw["s_per_frame"])
    lo, hi = lo + s_idle * n, hi + sw["s_per_frame"] * n
    steps.append(f"  3. eval: sweep {n} frames ({sw['tiles']} tiles{' + full frame' if sw['full_frame'] else ''}, "
                 f"{sw['backend']}: {s_idle:.2f} s per frame on idle cores, {sw['s_per_frame']:.2f} s now), match, "
                 f"bin by distance, intent, figure.png, run.rrd  ~{_span(s_idle * n, sw['s_per_frame'] * n)}")
    print("demo.sh will:")
    print(f"  {where}")
    print("\n".join(steps))
    print(f"estimated total: {_span(lo, hi)} on this machine ({os.cpu_count()} CPUs). The sweep was timed here "
          f"({sw['frames_timed']} frame(s) after a warm-up; {calib_s:.0f} s with the model load); render and "
          f"compositing are CPU seconds per frame measured on {REFERENCE['cpu']}.")


if __name__ == "__main__":
    from rangebench.env import configure

    configure()  # offline / headless settings (import rangebench sets none)
    main()
