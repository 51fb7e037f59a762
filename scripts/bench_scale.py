#!/usr/bin/env python
"""Benchmark of issue 14: serial vs ``--workers 2`` vs ``--ray auto`` on the same small
run, through the real CLI (``scenes render``, ``place``, ``eval``), all in one run.

For every mode it renders the footage into its own footage root, places into its own run
folder and evaluates it, then reports per stage the command's wall time, the stage's own
time (render loop / compositing / sweep, as the command measured it), frames/s and the
speed-up over serial, plus the per-unit costs (seconds per frame on one worker) that
``docs/scale-out.md`` projects from. It also checks that every mode wrote the same
clip.mp4, ground_truth.json and detections.json (byte-identical).

Targets (issue 14, on 2 cores): >= 1.6x for ``place`` and ``scenes render`` with 2
workers, and ``eval`` no slower than serial. On a shared machine the ratios are distorted
by the other processes' load: the load average at the start and end is printed with them.
Speed-ups are over the first mode given. ``cores`` is the CPU time the stage used over its
wall time: a serial stage that already keeps 1.5 of 2 cores busy can gain at most 2 / 1.5
from workers on that machine. Mode ``serial1core`` runs the serial commands pinned to one
core, the yardstick of how well workers scale (what each core adds).

    python scripts/bench_scale.py                        # 960x540, 2 sequences x 30 frames
    python scripts/bench_scale.py --size 640x360 --modes serial,workers2 --json
    python scripts/bench_scale.py --size 3840x2160 --sequence-length 120 --modes serial1core,serial,workers2 \
        --stages render,place
    python scripts/bench_scale.py --device cuda          # eval's sweep on the GPUs (torch), one per worker
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

MODES = {"serial": [], "serial1core": [], "workers2": ["--workers", "2"], "ray": ["--ray", "auto"]}
# modes whose command runs pinned to these CPUs (the serial path on one core: what a worker's
# share of the machine does alone, the yardstick of scaling efficiency)
PINNED = {"serial1core": {0}}


def cpu_name() -> str:
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def cli(args: list[str], env: dict, cpus: set[int] | None = None) -> tuple[dict, float]:
    t0 = time.perf_counter()
    pin = (lambda: os.sched_setaffinity(0, cpus)) if cpus else None
    r = subprocess.run([sys.executable, "-m", "rangebench.commands.cli", *args, "--json"], capture_output=True, text=True,
                       env=env, preexec_fn=pin)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"bench_scale: `rangebench {' '.join(args)}` failed:\n{r.stderr.strip()[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1]), wall


def per_frame(units: list[dict]) -> float | None:
    """Seconds per frame of one worker over the units, without the once-per-worker setup
    (imports, world, bodies or detector: ``setup_s``), the projection's unit cost."""
    s = sum(u["seconds"] - u.get("setup_s", 0.0) for u in units)
    n = sum(u["frames"] for u in units)
    return round(s / n, 4) if n else None


def setup(units: list[dict]) -> float | None:
    """Mean once-per-worker setup seconds (the units that paid it: the first on each worker)."""
    paid = [u["setup_s"] for u in units if u.get("setup_s", 0.0) > 0.5]
    return round(sum(paid) / len(paid), 2) if paid else None


def run_mode(mode: str, a, root: Path) -> dict:
    extra = MODES[mode]
    base = root / mode
    shutil.rmtree(base, ignore_errors=True)
    env = dict(os.environ, RANGEBENCH_FOOTAGE=str(base / "footage"), RANGEBENCH_RUNS=str(base / "runs"))
    n = a.sequences * a.sequence_length
    out: dict = {"mode": mode, "stages": {}}
    cpus = PINNED.get(mode)

    res, wall = cli(["scenes", "render", a.scene, "--size", a.size, "--frames", str(n), *extra], env, cpus)
    meta = json.loads((Path(res["folder"]) / "scene.json").read_text())
    t = meta["timings"]
    out["stages"]["render"] = {"wall_s": round(wall, 2), "stage_s": t["loop_s"], "frames": n,
                               "frames_per_s": round(n / t["loop_s"], 3),
                               "unit_s_per_frame": per_frame(t.get("units", [])),
                               "worker_setup_s": setup(t.get("units", [])), "world_s": t["world_s"],
                               "encode_s": t["encode_s"],
                               # cores the stage kept busy: CPU seconds (workers included) / its wall time
                               "cores_used": round(t["cpu_s_per_frame"] * n / t["loop_s"], 2)}
    out["clip_sha256"] = sha(Path(res["clip"]))

    run = base / "runs" / "bench"
    res, wall = cli(["place", "--scene", a.scene, "--size", a.size, "--sequences", str(a.sequences),
                     "--sequence-length", str(a.sequence_length), "--body", a.body, "--characters", "4",
                     "--cutouts", "1", "--seed", "0", "--out", str(run), *extra], env, cpus)
    t = res["timings"]
    out["stages"]["place"] = {"wall_s": round(wall, 2), "stage_s": t["render_s"], "frames": n,
                              "frames_per_s": round(n / t["render_s"], 3),
                              "unit_s_per_frame": per_frame(t.get("units", [])),
                              "worker_setup_s": setup(t.get("units", [])), "finalize_s": t.get("finalize_s"),
                              "cores_used": (round(t["cpu_s_per_frame"] * n / t["render_s"], 2)
                                             if t.get("cpu_s_per_frame") else None)}
    out["ground_truth_sha256"] = sha(run / "ground_truth.json")

    if "eval" not in a.stages:
        return out
    dev = [] if a.device == "cpu" else ["--backend", "torch", "--device", a.device]  # the GPU sweep: torch only
    res, wall = cli(["eval", "--run", str(run), "--bins", "10m", "--no-rerun", "--no-cache", *dev, *extra], env, cpus)
    t = res["timings"]
    man = json.loads((run / "eval_manifest.json").read_text())
    units = (man.get("sweep_scale_out") or {}).get("units", [])
    out["stages"]["eval"] = {"wall_s": round(wall, 2), "stage_s": t["sweep_s"], "frames": n,
                             "frames_per_s": round(n / t["sweep_s"], 3), "unit_s_per_frame": per_frame(units),
                             "worker_setup_s": setup(units), "after_sweep_s": round(t["total_s"] - t["sweep_s"], 3)}
    out["detections_sha256"] = sha(run / "detections.json")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="park")
    p.add_argument("--size", default="960x540")
    p.add_argument("--sequences", type=int, default=2)
    p.add_argument("--sequence-length", type=int, default=30)
    p.add_argument("--body", default="mannequin")
    p.add_argument("--modes", default="serial,workers2,ray")
    p.add_argument("--out", default="/tmp/rangebench_bench_scale")
    p.add_argument("--device", default="cpu", help="eval's detector: cpu (OpenVINO) or cuda / cuda:N (torch; "
                                                   "with --workers one GPU per worker)")
    p.add_argument("--stages", default="render,place,eval",
                   help="render,place (without eval) for a shorter run; render and place always run")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    a = p.parse_args()
    a.stages = {st for st in a.stages.split(",") if st}
    if not a.stages <= {"render", "place", "eval"} or not {"render", "place"} <= a.stages:
        sys.exit(f"bench_scale: --stages: expected render,place or render,place,eval, got {','.join(sorted(a.stages))}")
    modes = [m for m in a.modes.split(",") if m]
    for m in modes:
        if m not in MODES:
            sys.exit(f"bench_scale: --modes: unknown mode {m!r} (choose from {', '.join(MODES)})")
    if "ray" in modes:
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            print("bench_scale: ray is not installed (pip install '.[ray]'); skipping the ray mode", file=sys.stderr)
            modes.remove("ray")
    root = Path(a.out)
    load0 = os.getloadavg()
    results = [run_mode(m, a, root) for m in modes]
    load1 = os.getloadavg()
    base = results[0]["stages"]
    for r in results:
        for st, v in r["stages"].items():
            v["speedup_stage"] = round(base[st]["stage_s"] / v["stage_s"], 2)
            v["speedup_wall"] = round(base[st]["wall_s"] / v["wall_s"], 2)
    identical = {k: len({r[k] for r in results}) == 1 for k in ("clip_sha256", "ground_truth_sha256",
                                                                 "detections_sha256") if all(k in r for r in results)}
    doc = {"cpu": cpu_name(), "cores": os.cpu_count(), "loadavg_start": [round(x, 2) for x in load0],
           "loadavg_end": [round(x, 2) for x in load1], "size": a.size, "sequences": a.sequences,
           "sequence_length": a.sequence_length, "body": a.body, "eval_device": a.device, "results": results,
           "identical": identical,
           "note": "wall clock on a machine shared with other processes (see loadavg): ratios are of this run only"}
    if a.json:
        print(json.dumps(doc))
        return
    print(f"{doc['cpu']}, {doc['cores']} cores, load average {load0[0]:.1f} -> {load1[0]:.1f} (shared machine)")
    print(f"{a.size}, {a.sequences} x {a.sequence_length} frames, body {a.body}, eval on {a.device}")
    print(f"{'stage':<8}{'mode':<12}{'wall s':>9}{'stage s':>9}{'frames/s':>10}{'speed-up':>10}"
          f"{'s/frame/worker':>16}{'setup s':>9}{'cores':>7}")
    for st in ("render", "place", "eval"):
        for r in results:
            v = r["stages"].get(st)
            if v is None:
                continue
            cores = "-" if v.get("cores_used") is None else f"{v['cores_used']:.2f}"
            print(f"{st:<8}{r['mode']:<12}{v['wall_s']:>9.1f}{v['stage_s']:>9.1f}{v['frames_per_s']:>10.2f}"
                  f"{v['speedup_stage']:>9.2f}x{(v['unit_s_per_frame'] or 0):>16.3f}{(v['worker_setup_s'] or 0):>9.1f}"
                  f"{cores:>7}")
    print("identical outputs across modes: " + ", ".join(f"{k.replace('_sha256', '')} {'yes' if v else 'NO'}"
                                                         for k, v in identical.items()))


if __name__ == "__main__":
    from rangebench.env import configure

    configure()  # offline / headless settings (import rangebench sets none)
    main()
