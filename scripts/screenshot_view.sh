#!/usr/bin/env bash
# A screenshot of a run's Rerun recording as the viewer first shows it, without a display:
# for checking the default blueprint and labels by eye (not a test).
#   usage: scripts/screenshot_view.sh RUN_FOLDER_OR_RRD [OUT.png]   (default OUT: shot.png)
# Needs xvfb-run and a software Vulkan driver: apt-get install -y xvfb mesa-vulkan-drivers.
# The viewer decodes the H.264 video with an `ffmpeg` on PATH: imageio-ffmpeg's binary
# is put first (as `rangebench view` does).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
rrd="$1"
[[ -d "$rrd" ]] && rrd="$rrd/run.rrd"
out="${2:-shot.png}"
[[ -f "$rrd" ]] || { echo "error: $rrd: recording not found" >&2; exit 1; }
command -v xvfb-run >/dev/null || { echo "error: xvfb-run not found (apt-get install -y xvfb mesa-vulkan-drivers)" >&2; exit 1; }
ffdir="$("$root/.venv/bin/python" -c "from rangebench.commands.view import viewer_env; print(viewer_env()['PATH'].split(':')[0])")"
PATH="$ffdir:$PATH" xvfb-run -a "$root/.venv/bin/rerun" --window-size 1600x900 --screenshot-to "$out" "$rrd"
echo "$out"
