"""Benchmark: posing + crop-rendering one character at drone sizes (20-300 px tall).

    .venv/bin/python scripts/bench_bodies.py [--frames 30] [--json out.json]

A 4K camera (hfov 70 deg) 8 m up looks 15 deg down; the character stands on the
ground where it appears ``px`` tall. Per frame: LBS posing (``PosedSequence.vertices``)
and ``render_character`` (pyrender/EGL into the character's tight viewport, keypoint
projection and depth-tested visibility). Wall-clock medians, plus the process CPU time
(all threads, llvmpipe included): on a shared machine the CPU figure is the stable one.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--heights", default="20,50,100,200,300")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    from rangebench import camera
    from rangebench.bodies import generate_motion, get_body
    from rangebench.bodies.rendering import render_character
    from rangebench.render import Light, Renderer

    cam = camera.intrinsics(3840, 2160, hfov_deg=70)
    pose = camera.camera_pose([0.0, 0.0, 8.0], pitch_rad=np.radians(-15))
    motion = generate_motion("dancing", 0, n_frames=max(args.frames, 2))
    bodies = {"anny default (auto LOD)": ("anny", {}), "anny high (8k tris)": ("anny", {"auto_lod": False}),
              "anny low (2.5k tris)": ("anny", {"lod": "low"}),
              "mannequin wooden (8k tris)": ("mannequin", {}), "mannequin convex lod2 (1.3k tris)": ("mannequin", {"kind": "convex", "lod": 2})}
    rows = []
    with Renderer() as r:
        for label, (name, opts) in bodies.items():
            body = get_body(name, **opts)
            t0 = time.perf_counter()
            posed = body.pose(motion, height_m=1.75)
            setup_ms = (time.perf_counter() - t0) * 1e3
            for px in (int(v) for v in args.heights.split(",")):
                # the ground range at which a 1.75 m person is `px` tall along the optical axis' heading
                lo, hi = 1.0, 2000.0
                for _ in range(50):
                    mid = 0.5 * (lo + hi)
                    g = np.array([0.0, mid, 0.0])
                    h = camera.person_height_px(cam, pose, g[None], 1.75)[0]
                    lo, hi = (mid, hi) if h > px else (lo, mid)
                anchor = np.array([0.0, lo, 0.0])
                pose_ms, render_ms, cpu_ms, heights = [], [], [], []
                render_character(r, posed, 0, anchor, 0.3, cam, pose, Light())  # warm the GL target
                for t in range(args.frames):
                    posed._cache = None
                    cpu0 = time.process_time()
                    a = time.perf_counter()
                    posed.vertices(t)
                    b = time.perf_counter()
                    res, kp, vis, _ = render_character(r, posed, t, anchor, 0.3, cam, pose, Light())
                    c = time.perf_counter()
                    cpu_ms.append((time.process_time() - cpu0) * 1e3)
                    pose_ms.append((b - a) * 1e3)
                    render_ms.append((c - b) * 1e3)
                    ys = np.flatnonzero(res.rgba[..., 3].any(1))
                    heights.append(ys[-1] - ys[0] + 1)
                row = {"body": label, "target_px": px, "measured_px": float(np.median(heights)),
                       "distance_m": float(camera.slant_range_m(pose, anchor[None])[0]),
                       "pose_ms": float(np.median(pose_ms)), "render_ms": float(np.median(render_ms)),
                       "total_ms": float(np.median(np.add(pose_ms, render_ms))), "cpu_ms": float(np.median(cpu_ms)),
                       "setup_ms": setup_ms,
                       "viewport": list(res.viewport[2:])}
                rows.append(row)
                print(f"{label:34s} {px:4d} px (got {row['measured_px']:5.0f}, {row['distance_m']:6.1f} m): "
                      f"pose {row['pose_ms']:6.2f} ms + render {row['render_ms']:6.1f} ms = {row['total_ms']:6.1f} ms/frame "
                      f"(CPU {row['cpu_ms']:5.1f} ms, all threads)",
                      flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"frames": args.frames, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    from rangebench.env import configure

    configure()  # offline / headless settings (import rangebench sets none)
    main()
