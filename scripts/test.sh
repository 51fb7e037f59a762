#!/usr/bin/env bash
# Set up (if needed) and run the test suite. Extra arguments go to pytest, e.g.
#   bash scripts/test.sh -m slow        # the slow tests only
#   bash scripts/test.sh -m "slow or not slow"   # everything
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh || exit 1
.venv/bin/ruff check rangebench tests scripts || exit 1  # lint, import order, complexity cap
.venv/bin/python -m pytest -q "$@"
rc=$?
if [ $rc -eq 5 ]; then
  echo "no tests were collected" >&2
  exit 0
fi
exit $rc
