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


# --- sweeps (proto/sweepspec.py through the editor's validation) ---------------------------

SWEEP = {"mode": "sweep", "name": "s", "start_hz": "20", "end_hz": "40",
         "rate_oct_min": "12",
         "profile": [{"axis": "x", "breakpoints": [{"freq_hz": "20", "amp": "1"}]}]}


def _sweep(**edits):
    data = copy.deepcopy(SWEEP)
    data.update(edits)
    return data


def test_a_sweep_as_typed_text_is_valid_with_its_defaults():
    spec, issues, notes = v.validate(SWEEP, plant_info(), None)
    assert issues == [] and spec is not None and spec.profile[0].breakpoints[0].amp == 1.0
    assert spec.identification.method == "multisine" and spec.compression == 0.5
    assert notes == ["the FRF here does not cover the band: the drive is checked at Load"]


def test_bad_breakpoints_name_the_breakpoint_and_its_part():
    data = _sweep(profile=[
        {"axis": "x", "breakpoints": [{"freq_hz": "20", "amp": "0"}, {"freq_hz": "abc",
                                                                     "amp": "1"}]},
        {"axis": "y", "breakpoints": [{"freq_hz": "30"}]}])
    spec, issues, _ = v.validate(data, plant_info(), None)
    f = _fields(issues)
    assert spec is None and set(f) == {"profile.0.breakpoints.0.amp",
                                       "profile.0.breakpoints.1.freq_hz",
                                       "profile.1.breakpoints.0.amp"}
    assert "greater than 0" in f["profile.0.breakpoints.0.amp"] and "'0'" in \
        f["profile.0.breakpoints.0.amp"]
    assert "valid number" in f["profile.0.breakpoints.1.freq_hz"]
    assert f["profile.1.breakpoints.0.amp"] == "Field required"


def test_rules_inside_nested_models_are_named_by_their_full_path():
    """A nested model's own rule (ascending breakpoints, a channel twice, notching
    without a limit) raises a SpecError naming its field inside the model: the editor
    gets the whole dotted path from the top of the sweep."""
    data = _sweep(profile=[{"axis": "x", "breakpoints": [{"freq_hz": 30, "amp": 1},
                                                         {"freq_hz": 20, "amp": 1}]}],
                  notching={"response": [{"channel": "z", "limit": [{"freq_hz": 20, "amp": 5}]},
                                         {"channel": "z", "limit": [{"freq_hz": 20, "amp": 6}]}]})
    _, issues = v.static_any(data)
    f = _fields(issues)
    assert "must ascend" in f["profile.0.breakpoints.1.freq_hz"]
    assert "channel z given twice" in f["notching.response.1.channel"]
    _, issues = v.static_any(_sweep(notching={}))
    assert "notching needs a limit" in _fields(issues)["notching.leg_force_n"]
    _, issues = v.static_any(_sweep(notching={"response": [{"channel": "z", "limit": [
        {"freq_hz": 30, "amp": 1}, {"freq_hz": 25, "amp": "x"}]}]}))
    assert set(_fields(issues)) == {"notching.response.0.limit.1.amp"}


def test_whole_sweep_rules_name_their_field():
    for edits, field, text in [
        ({"end_hz": "10"}, "end_hz", "must be above start_hz"),
        ({"rate_hz_s": "1"}, "rate_hz_s", "exactly one of"),
        ({"spacing": "lin"}, "rate_oct_min", "spacing = \"log\""),
        ({"alarm_db": "4"}, "abort_db", "must be >= alarm_db"),
        ({"identification": {"method": "stepped"}}, "identification.method", "multisine"),
    ]:
        spec, issues = v.static_any(_sweep(**edits))
        assert spec is None and text in _fields(issues)[field], (edits, issues)
    data = _sweep(profile=[SWEEP["profile"][0], SWEEP["profile"][0]])
    assert "axis x given twice" in _fields(v.static_any(data)[1])["profile.1.axis"]
    assert "mode" not in _fields(v.static_any(_sweep(modee="x"))[1])  # unknown: named
    assert "Extra inputs" in _fields(v.static_any(_sweep(modee="x"))[1])["modee"]


def test_rig_checks_of_a_sweep_name_band_notching_and_channel():
    data = _sweep(end_hz="400", notching={"leg_force_n": [{"freq_hz": 20, "amp": 50}],
                                          "response": [{"channel": "B7", "limit": [
                                              {"freq_hz": 20, "amp": 5}]}]})
    spec, issues, _ = v.validate(data, plant_info(), None)
    f = _fields(issues)
    assert spec is None and "outside the rig's band" in f["end_hz"]
    data["end_hz"] = "40"
    f = _fields(v.validate(data, plant_info(), None)[1])
    assert "above the legs' peak force 45 N" in f["notching.leg_force_n.0.amp"]
    assert "'B7' not an axis or a channel" in f["notching.response.0.channel"]


def test_the_sweeps_drive_is_predicted_from_an_frf_covering_the_band():
    """20-40 Hz with the diagonal FRF (0.1 (m/s^2)/N): 200 mg on x is 19.6 N peak on
    leg 1 (13.9 N RMS, within 16 N); 250 mg is 17.3 N RMS, refused before anything is
    sent, blamed on the profile; notched at 20 N peak, the same reference passes."""
    frf = diagonal_frf((10.0, 50.0))
    ok = _sweep(profile=[{"axis": "x", "breakpoints": [{"freq_hz": 20, "amp": 200}]}])
    spec, issues, notes = v.validate(ok, plant_info(), frf)
    assert issues == [] and notes == [] and spec is not None
    bad = _sweep(profile=[{"axis": "x", "breakpoints": [{"freq_hz": 20, "amp": 250}]}])
    spec, issues, _ = v.validate(bad, plant_info(), frf)
    assert spec is None and [i.field for i in issues] == ["profile"]
    assert "leg 1: predicted RMS force 17.34 N" in issues[0].message
    notched = {**bad, "notching": {"leg_force_n": [{"freq_hz": 20, "amp": 20}]}}
    assert v.validate(notched, plant_info(), frf)[1] == []
    # an FRF short of the band: nothing predicted here, said so
    assert v.validate(bad, plant_info(), diagonal_frf((25.0, 50.0)))[1:] == (
        [], ["the FRF here does not cover the band: the drive is checked at Load"])
