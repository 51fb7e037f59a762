"""Re-record the golden documents of tests/test_golden.py (tests/golden/<park|resort>/) and
say what moved against the ones they replace, with the same comparator the test uses.

    .venv/bin/python scripts/record_goldens.py              # ground truth + metrics; frozen detections kept
    .venv/bin/python scripts/record_goldens.py --resweep    # also re-freeze the composite video(s) and
                                                            # their detections.json (OpenVINO f32)
    .venv/bin/python scripts/record_goldens.py --check      # compare only, write nothing

Metrics are always computed from the frozen detections.json (the one kept, or the one just
swept with --resweep). Re-sweep when place's output changed (composite frames or ground
truth) beyond what another CPU moves, since the frozen detections belong to the frozen
frames; a change in eval alone (matching, tracking, binning, new metrics fields) needs no
re-sweep.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _doc_moves(name: str, old_path: Path, new_doc) -> list[str]:
    from tests.helpers.golden_compare import compare, report

    if not old_path.exists():
        return [f"{name}: new (no golden document before)"]
    moved = compare(json.loads(old_path.read_text()), new_doc)
    return [f"{name}: unchanged within tolerance"] if not moved else report(moved, name, limit=50, hint=False).splitlines()


def _write(path: Path, doc, indent) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=indent, sort_keys=indent is not None) + "\n")


def record(protocol: str, root: Path, resweep: bool, check: bool) -> list[str]:
    """Place and eval one golden run under ``root``; returns the lines saying what moved."""
    from tests.helpers import golden_runs as G

    out_dir = G.GOLDEN_DIR / protocol
    run = G.place(root, protocol)
    frozen = out_dir / "detections.json"
    lines = []
    if resweep or not frozen.exists():
        G.evaluate(run, None)  # the detector on this machine, f32, on this place's frames
        swept = json.loads((run / "detections.json").read_text())
        lines += _detection_moves(frozen, swept)
        frozen_now = root / f"{protocol}_frozen" / "detections.json"
        frozen_now.parent.mkdir()
        shutil.copyfile(run / "detections.json", frozen_now)
        for clip in G.clip_files(run):  # the frames those detections were found in
            shutil.copyfile(clip, frozen_now.parent / clip.name)
    else:
        frozen_now = frozen
    metrics = G.normalised_metrics(G.evaluate(run, frozen_now))
    gt = json.loads((run / "ground_truth.json").read_text())
    lines += _doc_moves(f"{protocol}/ground_truth.json", out_dir / "ground_truth.json", gt)
    lines += _doc_moves(f"{protocol}/metrics.json", out_dir / "metrics.json", metrics)
    if not check:
        if frozen_now != frozen:
            out_dir.mkdir(parents=True, exist_ok=True)
            for f in frozen_now.parent.iterdir():
                shutil.copyfile(f, out_dir / f.name)
        _write(out_dir / "ground_truth.json", gt, None)
        _write(out_dir / "metrics.json", metrics, 1)
    return lines


def _detection_moves(frozen: Path, swept: list) -> list[str]:
    from tests.helpers.golden_compare import compare_detections

    if not frozen.exists():
        return [f"{frozen.parent.name}/detections.json: new ({len(swept)} detections)"]
    moved = compare_detections(json.loads(frozen.read_text()), swept)
    name = f"{frozen.parent.name}/detections.json"
    return [f"{name}: unchanged within tolerance"] if not moved else [f"{name}:"] + [f"  {m}" for m in moved[:50]]


def main(argv=None) -> int:
    from tests.helpers import golden_runs as G

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resweep", action="store_true", help="run the detector (OpenVINO f32) and re-freeze detections.json")
    ap.add_argument("--check", action="store_true", help="compare with the golden documents, write nothing")
    ap.add_argument("--only", choices=G.PROTOCOLS, help="one protocol")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="rangebench-goldens-") as tmp:
        root = Path(tmp)
        G.write_scenes(root)
        os.environ["RANGEBENCH_FOOTAGE"] = str(root / "footage")
        os.environ["RANGEBENCH_RUNS"] = str(root / "runs")
        for protocol in [a.only] if a.only else G.PROTOCOLS:
            for line in record(protocol, root, a.resweep, a.check):
                print(line)
    print("checked, nothing written" if a.check else f"written to {G.GOLDEN_DIR}")
    return 0


if __name__ == "__main__":
    from rangebench.env import configure

    configure()  # offline / headless settings (import rangebench sets none)
    raise SystemExit(main())
