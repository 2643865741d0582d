"""CI's share of the chaos suite (tests/reliability/chaos.py): a few seeded injections,
bounded in time. The full suite: `python -m tests.reliability.chaos --injections 200`."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.reliability.chaos import run

pytestmark = pytest.mark.integration


def test_a_few_seeded_faults_end_safe_reported_and_recoverable(tmp_path: Path) -> None:
    out = run(4, seed=14, tmp=tmp_path, budget_s=240.0)
    print(out)
    assert out["injections"] >= 2
    assert out["failures"] == [] and out["crashes"] == 0 and out["bad_recordings"] == 0
    assert out["force_after_trip"] == 0 and out["next_run_failed"] == 0
