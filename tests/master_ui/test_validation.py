import copy

import numpy as np
import pytest
from numpy.testing import assert_allclose

from microvib.master_ui.core import validation as v
from tests.master_ui.helpers import TABLE5, diagonal_frf, plant_info


def _fields(issues):
    return {i.field: i.message for i in issues}


def test_frequency_zero_and_text_in_a_number_field_name_their_fields():
    spec, issues = v.static_issues({"name": "t", "lines": [{"freq_hz": "0", "x_mg": "abc"}]})
    f = _fields(issues)
    assert spec is None
    assert "greater than 0" in f["lines.0.freq_hz"] and "'0'" in f["lines.0.freq_hz"]
    assert "valid number" in f["lines.0.x_mg"] and "'abc'" in f["lines.0.x_mg"]


def test_missing_frequency_and_all_zero_line():
    _, issues = v.static_issues({"name": "t", "lines": [{"x_mg": "3"}, {"freq_hz": "10"}]})
    f = _fields(issues)
    assert f["lines.0.freq_hz"] == "Field required"
    assert f["lines.1"].startswith("every target is zero")


def test_duplicate_line_blames_the_second():
    _, issues = v.static_issues({"name": "t", "lines": [{"freq_hz": 5, "x_mg": 1},
                                                        {"freq_hz": "5.0", "y_mg": 1}]})
    assert "duplicate line" in _fields(issues)["lines.1.freq_hz"]


def test_valid_numbers_as_text_pass():
    spec, issues = v.static_issues({"name": "t", "lines": [{"freq_hz": "20", "x_mg": "3.5"}],
                                    "iteration": {"count": "2"}})
    assert issues == [] and spec.lines[0].x_mg == 3.5 and spec.iteration.count == 2


def test_frequency_outside_the_band():
    spec, issues, _ = v.validate({"name": "t", "lines": [{"freq_hz": 400, "x_mg": 1}]},
                                 plant_info(), None)
    assert spec is None and "outside the rig's band" in _fields(issues)["lines.0.freq_hz"]


def test_force_over_the_limit_blames_the_amplitude_field():
    data = copy.deepcopy(TABLE5)
    data["lines"][1]["y_mg"] = 600  # 600 mg / 0.1 (m/s^2)/N = 58.8 N on leg 2 > 45 N
    spec, issues, notes = v.validate(data, plant_info(), diagonal_frf())
    f = _fields(issues)
    assert spec is None and notes == []
    assert "leg 2: predicted peak force" in f["lines.1.y_mg"]
    assert "exceeds the limit 45 N" in f["lines.1.y_mg"]


def test_table5_within_limits_is_valid():
    spec, issues, notes = v.validate(TABLE5, plant_info(), diagonal_frf())
    assert issues == [] and notes == [] and spec is not None


def test_no_frf_means_a_note_not_an_error():
    spec, issues, notes = v.validate(TABLE5, plant_info(), None)
    assert spec is not None and issues == []
    assert any("no FRF yet" in n for n in notes)
    spec, issues, notes = v.validate(TABLE5, None, None)
    assert spec is not None and "no plant description" in notes[0]


def test_frf_interpolates_between_lines_and_refuses_outside():
    frf = diagonal_frf([10.0, 30.0])
    frf.h[1] *= 3.0
    assert_allclose(v.frf_at(frf, 20.0)[0, 0], 0.2)
    assert v.frf_at(frf, 30.0 + 1e-9)[0, 0] == pytest.approx(0.3)
    assert v.frf_at(frf, 40.0) is None
    force, missing = v.predicted_force(v.static_issues(
        {"name": "t", "lines": [{"freq_hz": 20, "x_mg": 10}, {"freq_hz": 50, "x_mg": 1}]})[0],
        frf)
    assert missing == [1]
    assert_allclose(abs(force[0, 0]), 10 * 9.80665e-3 / 0.2)
    assert np.all(force[1] == 0)


def test_frf_table_sorts_lines():
    from tests.master_ui.helpers import frf_msg

    msg = frf_msg(diagonal_frf([300.0, 20.0]))
    table = v.frf_table(msg)
    assert_allclose(table.freqs_hz, [20.0, 300.0])
