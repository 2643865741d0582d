"""The fast subset's guard (tests/conftest.py): an unmarked test that starts a Python
process or a Zenoh session fails; a library's own helper process does not."""

from __future__ import annotations

import subprocess
import sys

import pytest
import zenoh

from tests.conftest import UnmarkedIntegration, _no_processes_or_sessions


def test_the_guard_refuses_python_processes_and_sessions_but_not_helpers() -> None:
    with _no_processes_or_sessions("meta"):
        with pytest.raises(UnmarkedIntegration, match="starts a process"):
            subprocess.run([sys.executable, "-c", "pass"], check=True)
        with pytest.raises(UnmarkedIntegration, match="Zenoh session"):
            zenoh.open(zenoh.Config())
        assert subprocess.run(["true"], check=True).returncode == 0  # ldconfig-like helpers

