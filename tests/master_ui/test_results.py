import json

import pytest

from microvib.master_ui.core import results as res
from microvib.proto import messages as m

MG = 9.80665e-3


def _line(axis, f, target, actual, err=0.0, off=0.0, status="pass"):
    return m.LineResult(axis=axis, freq_hz=f, target=target, actual=actual, phase_rad=0.0,
                        error_pct=err, offaxis_pct=off, status=status)


def _results(lines, name="t"):
    return m.ResultsMsg(run_uid="u1", test_name=name, k=1000,
                        iteration=0, lines=lines)


def test_rows_keep_target_axes_in_operator_units_with_offaxis_residual():
    msg = _results([_line("x", 5.0, 90 * MG, 81.73 * MG, err=-9.19),
                    _line("y", 5.0, 0.0, 0.2 * MG, off=0.22),
                    _line("rz", 5.0, 0.0, 0.01, off=1.4)])
    rows = res.rows_from_results(msg)
    assert len(rows) == 1
    r = rows[0]
    assert (r.axis, r.unit, r.status) == ("x", "mg", "pass")
    assert r.target == pytest.approx(90.0) and r.actual == pytest.approx(81.73)
    assert r.error_pct == pytest.approx(-9.19)
    assert r.offaxis_pct == pytest.approx(1.4)


def test_rotation_rows_are_in_mrad_s2():
    rows = res.rows_from_results(_results([_line("rx", 20.0, 5.0, 4.97578, err=-0.48)]))
    assert rows[0].unit == "mrad/s^2"
    assert rows[0].target == pytest.approx(5000.0) and rows[0].actual == pytest.approx(4975.78)


def test_json_has_exactly_the_documented_layout():
    rows = res.rows_from_results(_results([_line("x", 5.0, 90 * MG, 81.7 * MG, err=-9.2)]))
    doc = res.run_json(res.RunSummary("paper-table3", 0, "stepped", 12.3, 40.0, 0.5), rows)
    assert json.loads(json.dumps(doc)) == doc
    assert set(doc) == {"test", "status", "lines", "iterations", "identification", "timing"}
    assert set(doc["lines"][0]) == {"axis", "freq_hz", "target", "actual", "unit",
                                    "error_pct", "offaxis_pct", "status", "uncertainty",
                                    "window_s"}
    assert doc["status"] == doc["lines"][0]["status"] == "pass"
    assert doc["identification"] == {"method": "stepped", "emulated_s": 12.3}
    assert doc["timing"] == {"emulated_s": 40.0, "wall_s": 0.5}
    assert doc["lines"][0]["unit"] == "mg"


def test_table_text_shows_every_row_and_the_worst_error():
    msg = _results([_line("x", 5.0, 90 * MG, 81.73 * MG, err=-9.19, status="alarm"),
                    _line("y", 10.0, 95 * MG, 96.24 * MG, err=1.31)])
    text = res.table_text(res.rows_from_results(msg))
    assert "81.73" in text and "96.24" in text and "ALARM" in text and "PASS" in text
    assert "max |error| 9.19 % (x, 5 Hz); 1/2 pass" in text


def test_csv_header_and_rows():
    rows = res.rows_from_results(_results([_line("z", 100.0, 80 * MG, 81.37 * MG, err=1.71)]))
    lines = res.csv_text(rows).splitlines()
    assert lines[0] == ",".join(res.CSV_FIELDS)
    assert lines[1].startswith("t,z,100.0,80.0")


def test_bands_include_offaxis_lines():
    ok = _results([_line("x", 5.0, MG, MG), _line("y", 5.0, 0.0, 0.0)])
    bad = _results([_line("x", 5.0, MG, MG), _line("y", 5.0, 0.0, MG, off=100, status="abort")])
    assert res.all_within_bands([ok])
    assert not res.all_within_bands([ok, bad])


def test_one_verdict_a_row_carries_the_worst_of_its_line():
    """An off-axis alarm at a line makes that line's row ALARM (the table said PASS while
    the HDF5 rows said alarm); the JSON, the run status and the exit code follow it."""
    msg = _results([_line("x", 5.0, MG, MG), _line("y", 5.0, 0.0, 0.06 * MG, off=6.0,
                                                   status="alarm"),
                    _line("z", 9.0, MG, MG, status="uncertain")])
    rows = res.rows_from_results(msg)
    assert [r.status for r in rows] == ["alarm", "uncertain"]
    status = res.run_status([msg], [])
    doc = res.run_json(res.RunSummary("t", 0, "stepped", 1.0, 2.0, 0.1), rows, status)
    assert status == doc["status"] == "alarm" and res.exit_code(status) == 1
    text = res.table_text(rows)
    assert "ALARM" in text and "UNCERTAIN" in text and "0/2 pass, 1 uncertain, 1 alarm" in text
    only_uncertain = _results([_line("z", 9.0, MG, MG, status="uncertain")])
    assert res.exit_code(res.run_status([only_uncertain], [])) == 0
    assert res.exit_code(res.run_status([], ["aborted"])) == 3
