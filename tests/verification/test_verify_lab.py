"""`microvib verify` in small: seeded random line sets on the paper rig and on the light
payload (modes in the band), each through a real lab over loopback, every figure checked
against the recorded raw channels and the true motion (the full set: `microvib verify`)."""

from __future__ import annotations

from pathlib import Path

import pytest

from microvib.verify import cases_for, run_group, summarise

pytestmark = pytest.mark.integration

ISSUE_CASE = {  # issue 10: a 1 mg line beside a 50 mg one, no common whole-period window
    "name": "incommensurate", "ramp_s": 2.0, "settle_s": 3.0, "dwell_s": 2.0,
    "alarm_pct": 5.0, "abort_pct": 30.0,
    "identification": {"method": "stepped", "level": 0.2, "settle_s": 2.0, "periods": 20},
    "lines": [{"freq_hz": 7.4535, "x_mg": 1.0}, {"freq_hz": 33.0, "y_mg": 50.0}]}


@pytest.mark.parametrize("rig_name", ["paper", "light-payload"])
def test_random_line_sets_hold_against_the_truth(rig_name: str, tmp_path: Path) -> None:
    specs = cases_for(rig_name, 2, 11, "mixed")
    cases = run_group(rig_name, 4242, specs, tmp_path, iterate=3)
    failures = [f"{c.name}: {f}" for c in cases for f in c.failures]
    assert not failures, "\n".join(failures)
    figures = summarise(cases)
    print(rig_name, figures)
    assert figures["false_alarms"] == 0 and figures["axes_checked"] >= 12
    assert figures["max_raw_vs_reported_rel"] < 1e-6


def test_incommensurate_lines_no_longer_abort(tmp_path: Path) -> None:
    (case,) = run_group("paper", 1, [ISSUE_CASE], tmp_path, iterate=3)
    assert not case.failures, case.failures
    assert case.plain is not None and case.iterated is not None
    reported = max(100 * c.reported / c.ref for c in case.plain.lines if c.target == 0)
    assert reported < 1.0  # it had reported 62.7 % and aborted; the truth is checked too
    assert all(c.status == "pass" for c in case.plain.lines)
