#!/usr/bin/env bash
# The far model against the COCO model on the held-out park seed of docs/export.md
# ("Held-out park seed 31"): places seed 31 (3 sequences, characters to 250 m), evaluates
# a copy per setting (COCO at 0.25; far at its own threshold, uniform and adaptive range;
# every 6th frame), compares the two uniform runs and prints one table. About 25 min on a
# 2-core CPU; finished steps are reused when rerun.
#   bash scripts/bench_far_range.sh [WORKDIR]        (default: runs/bench_far_range)
set -euo pipefail
cd "$(dirname "$0")/.."
RB=.venv/bin/rangebench
W=${1:-runs/bench_far_range}
mkdir -p "$W"
[ -f "$W/heldout_s31/ground_truth.json" ] ||
  $RB place --scene park --seed 31 --sequences 3 --range-m 20,250 --out "$W/heldout_s31"
evaluate() {  # name, eval flags...
  local d="$W/$1"
  shift
  if [ ! -f "$d/metrics.json" ]; then
    rm -rf "$d"
    cp -al "$W/heldout_s31" "$d"  # hard links: eval writes its own files beside the placed run's
    rm -f "$d"/metrics.json "$d"/detections.json "$d"/eval_manifest.json "$d"/run.rrd
    $RB eval --run "$d" --stride 6 --no-intent --no-rerun "$@" > "$d.log"
  fi
}
evaluate coco
evaluate far_uniform --model far
evaluate far_adaptive --model far --tiling adaptive --adaptive-goal range
$RB compare "$W/coco" "$W/far_uniform" --out "$W/compare.png" > "$W/compare.log"
.venv/bin/python - "$W" <<'EOF'
import json
import sys
from pathlib import Path

w = Path(sys.argv[1])


def d50(s):
    if s.get("d50_m") is not None:
        lo, hi = s["d50_ci_m"]
        return f"{s['d50_m']:.0f} m [{lo:.0f}, {hi:.0f}]"
    b = s.get("d50_bracket_m")
    return f"between {b[0]:.0f} and {b[1]:.0f} m" if b else "not placed"


print(f"{'run':<14} {'conf':>5} {'avatar D50':>26} {'h50 px':>7} {'real cutouts >= 0.5':>20} {'unmatched/frame':>16}")
for name in ("coco", "far_uniform", "far_adaptive"):
    m = json.loads((w / name / "metrics.json").read_text())
    a = m["summary"]["series"]["avatar"]
    real = [r for r in m["rows"] if r["source"] == "real cutout"]
    found = sum(r["detection_rate"] >= 0.5 for r in real)
    h50 = f"{a['h50_px']:.0f}" if a.get("h50_px") is not None else "-"
    u = m["unmatched"]["overall"]
    print(f"{name:<14} {m['conf']:>5g} {d50(a):>26} {h50:>7} {f'{found} of {len(real)}':>20} "
          f"{u['unmatched_per_frame']:>16.2f}")
print(f"figure: {w / 'compare.png'}")
EOF
