#!/usr/bin/env python
"""Benchmark `rangebench place`: composite frames/s at 4K with 10 characters.

Renders (or reuses the cached) park footage of ``--frames`` frames at ``--size``, then
times one placement sequence of that length (decode + 10 characters rendered in their
viewports + occlusion, shadows, footage look + H.264 encode + ground truth). The scene
render is excluded (cached footage is what a placement run starts from).

    .venv/bin/python scripts/bench_place.py                      # 3840x2160, 30 frames, anny
    .venv/bin/python scripts/bench_place.py --body mannequin --frames 30
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="park")
    ap.add_argument("--size", default="3840x2160")
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--characters", type=int, default=10)
    ap.add_argument("--cutouts", type=int, default=2)
    ap.add_argument("--body", default="anny")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="veryfast", help="x264 preset of the composite")
    args = ap.parse_args()

    from rangebench import protocols
    from rangebench.commands._common import parse_size
    from rangebench.place import PlaceConfig
    from rangebench.place.run import run_place
    from rangebench.scenes import open_scene

    w, h = parse_size(args.size)
    t0 = time.perf_counter()
    scene = open_scene(args.scene, size=(w, h), frames=args.frames, progress=True)
    scene_s = time.perf_counter() - t0
    cfg = PlaceConfig(scene=args.scene, seed=args.seed, sequences=1, characters=args.characters,
                      cutouts=args.cutouts, body=args.body, size=(w, h), sequence_length=args.frames,
                      preset=args.preset)
    with tempfile.TemporaryDirectory() as tmp:
        t1 = time.perf_counter()
        res = run_place(cfg, os.path.join(tmp, "bench"), show_progress=True, scene=scene, protocol=protocols.for_scene)
        total_s = time.perf_counter() - t1
    t = res["timings"]
    out = {"size": [w, h], "frames": args.frames, "characters": args.characters, "cutouts_placed": res["counts"]["cutout"],
           "body": args.body, "preset": args.preset,
           "frames_per_s": t["frames_per_s"], "cpu_s_per_frame": t.get("cpu_s_per_frame"),
           # on an idle machine the wall time per frame lies between cpu / cores (all stages
           # overlap) and cpu (none do): frames/s bounds independent of other users' load
           "idle_frames_per_s_bounds": ([round(1 / t["cpu_s_per_frame"], 2), round(os.cpu_count() / t["cpu_s_per_frame"], 2)]
                                        if t.get("cpu_s_per_frame") else None),
           "render_s": t["render_s"], "stages_s": t.get("stages_s"),
           "finalize_s": t.get("finalize_s"), "run_total_s": round(total_s, 2), "scene_open_s": round(scene_s, 2),
           "cpu_count": os.cpu_count(), "load_avg_1min": os.getloadavg()[0], "machine": platform.processor() or platform.machine()}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    from rangebench.env import configure

    configure()  # offline / headless settings (import rangebench sets none)
    main()
