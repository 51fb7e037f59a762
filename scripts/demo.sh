#!/usr/bin/env bash
# Set up (if needed) and run the main job on the embedded default scene:
# render the procedural park (cached), place characters, sweep and evaluate by distance.
# Extra arguments go to `rangebench place` (e.g. --sequences 2 --size 1920x1080).
# The run folder is named by those options (runs/park_seed0, runs/park_seed0_seq1 for
# --sequences 1, ...; the next free one, _2, _3, when it holds a run of other options):
# scripts/demo_plan.py picks it and says so in its plan, before any work.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
RB=.venv/bin/rangebench
RUN=$(.venv/bin/python scripts/demo_plan.py --run-folder "$@") || RUN=""
OUT=()
if [ -n "$RUN" ]; then OUT=(--out "$RUN"); fi
# what will run, where, and how long it should take here (times the sweep for ~2 s)
.venv/bin/python scripts/demo_plan.py "$@" >&2 || echo "(no time estimate: scripts/demo_plan.py failed)" >&2
$RB place --scene park "$@" ${OUT[@]+"${OUT[@]}"}  # checks the folder against the options before rendering
if [ -n "$RUN" ]; then
  $RB eval --run "$RUN" --bins 10m
  echo "Open the recording with: $RB view $RUN" >&2
else
  $RB eval --bins 10m
  echo "Open the recording with: $RB view  (latest run)" >&2
fi
