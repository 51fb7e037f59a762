#!/usr/bin/env bash
# Set up rangebench on a fresh machine: system packages, a virtual environment in .venv
# with the pinned dependencies, and the package itself (editable). Safe to rerun: it
# skips what is already done (keyed by a hash of pyproject.toml).
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3.11}
VENV=.venv

need_apt=()
command -v xvfb-run >/dev/null 2>&1 || need_apt+=(xvfb)
[ -e /usr/lib/x86_64-linux-gnu/libEGL_mesa.so.0 ] || [ -e /usr/lib/aarch64-linux-gnu/libEGL_mesa.so.0 ] || need_apt+=(libegl1 libegl-mesa0 libgl1-mesa-dri libgles2)
if [ ${#need_apt[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing system packages: ${need_apt[*]}" >&2
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}") >/dev/null \
      || echo "setup: warning: could not install ${need_apt[*]} (some tests will be skipped)" >&2
  else
    echo "setup: warning: missing system packages ${need_apt[*]}; install them with apt-get" >&2
  fi
fi

if ! "$PY" -c "import tkinter" >/dev/null 2>&1; then
  echo "setup: note: $PY has no tkinter; the mavplayback interoperability test will be skipped" >&2
fi

[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
stamp="$VENV/.rangebench-setup"
want=$(cat pyproject.toml | sha256sum | cut -c1-16)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup: installing Python dependencies into $VENV (first time: a few minutes)" >&2
  "$VENV/bin/python" -m pip install -q --upgrade pip wheel setuptools
  # torch first, from the exact pins (they lie on disk for Python 3.11 on these machines).
  "$VENV/bin/python" -m pip install -q torch==2.14.1 torchvision==0.29.1
  # the ray extra too, so that the --ray tests (tests/core/test_scale.py) run rather than skip
  "$VENV/bin/python" -m pip install -q -e ".[dev,ray]"
  echo "$want" > "$stamp"
fi
"$VENV/bin/python" -c "import rangebench" >/dev/null
echo "setup: ok ($VENV)" >&2
