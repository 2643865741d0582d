"""CONTRIBUTING.md stays true: every repository path it names exists."""

from __future__ import annotations

import re

from tests.conftest import REPO

# A backticked token that looks like a path into the repository (a folder or a file).
_PATH = re.compile(r"`([A-Za-z0-9_.][A-Za-z0-9_./-]*/[A-Za-z0-9_./-]*"
                   r"|[A-Za-z0-9_-]+\.(?:py|md|toml|json5|yml|sh))`")


def named_paths(text: str) -> set[str]:
    return {m.group(1).rstrip("/") for m in _PATH.finditer(text)
            if not m.group(1).startswith(("microvib/<", "http"))}


def test_every_path_named_in_contributing_exists() -> None:
    paths = named_paths((REPO / "CONTRIBUTING.md").read_text())
    assert len(paths) > 30  # the pattern still finds what the file names
    missing = sorted(p for p in paths if not (REPO / p).exists())
    assert not missing, f"CONTRIBUTING.md names paths that do not exist: {missing}"


def test_the_path_pattern_catches_a_missing_file() -> None:
    assert named_paths("see `services/controller/core/nowhere.py` and `setup.py`") == {
        "services/controller/core/nowhere.py", "setup.py"}
