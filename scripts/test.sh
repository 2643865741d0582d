#!/usr/bin/env bash
# The test command: ruff, the type check, then the whole pytest suite. Exit code is
# pytest's, except that "no tests collected" (5) is a failure too.
set -uo pipefail
cd "$(dirname "$0")/.."
.venv/bin/ruff check . || exit 1
bash scripts/typecheck.sh || exit 1
.venv/bin/python -m pytest -q -p no:cacheprovider "$@"
code=$?
if [ "$code" = 5 ]; then
  echo "test: pytest collected no tests" >&2
  exit 1
fi
exit "$code"
