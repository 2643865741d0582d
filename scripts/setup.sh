#!/usr/bin/env bash
# Set up everything microvib needs on a fresh Debian machine with Python >= 3.11:
# a virtual environment in .venv with the project (editable) and its test extras, and
# Debian's chromium for the browser tests. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  # Browser tests drive Debian's chromium through Playwright (no browser download needed).
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium \
     >/dev/null) || echo "setup: chromium not installed; browser tests will be skipped" >&2
fi
# Compile the numba kernels once (about 20 s cold), so no service pays it at its first block.
.venv/bin/python -m microvib.plant_sim --warmup >/dev/null
.venv/bin/python -c "from microvib.controller.core.kernels import warm_up; warm_up()"
.venv/bin/python -c "from microvib.daq.core.pipeline import warm_up; warm_up()"
echo "setup: done (.venv)"
