#!/usr/bin/env bash
# Set up (if needed) and run the main job on the embedded default scene:
# render the procedural park (cached), place characters, sweep and evaluate by distance.
# Extra arguments go to `rangebench place` (e.g. --sequences 2 --size 1920x1080).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
RB=.venv/bin/rangebench
# what will run and how long it should take here (times the sweep for ~2 s)
.venv/bin/python scripts/demo_plan.py "$@" >&2 || echo "(no time estimate: scripts/demo_plan.py failed)" >&2
$RB place --scene park "$@"
$RB eval --bins 10m
echo "Open the recording with: $RB view  (latest run)" >&2
