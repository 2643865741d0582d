#!/usr/bin/env bash
# The type check: mypy over the import names (microvib.proto, microvib.controller, ...).
# The folders map to those names through setup.py's package_dir, which an editable
# install serves with an import hook mypy cannot follow; so a tree of symlinks in
# .typecheck/ (gitignored, rebuilt each run) lays the folders out as they import.
# Strictness per package is in pyproject.toml ([tool.mypy] and its overrides).
set -euo pipefail
cd "$(dirname "$0")/.."
tree=.typecheck
rm -rf "$tree"
mkdir -p "$tree/microvib"
for f in microvib/*.py; do
  ln -s "../../$f" "$tree/microvib/$(basename "$f")"
done
# import name -> folder, as in setup.py's ROOTS
while read -r name folder; do
  ln -s "../../$folder" "$tree/microvib/$name"
done <<'ROOTS'
proto proto
driver driver
controller services/controller
plant_sim services/plant_sim
daq services/daq
master_ui services/master_ui
ads services/ads
ROOTS
MYPYPATH="$tree" exec .venv/bin/python -m mypy --config-file pyproject.toml -p microvib "$@"
