"""TestSpec: presets, static validation naming the field, rig-dependent checks."""

import numpy as np
import pytest

from microvib.proto.messages import LegLimits
from microvib.proto.testspec import (
    MG_M_S2,
    SpecError,
    check_drive_limits,
    check_for_rig,
    load_tests,
    parse_spec,
    preset_names,
    tests_from_toml,
)

GOOD = {"name": "t1", "lines": [{"freq_hz": 20.0, "x_mg": 3.0}]}


def _with(**kw):
    d = {**GOOD, **kw}
    return d


def test_presets_load_with_the_papers_rows():
    assert {"paper-table2", "paper-table3", "paper-table4", "paper-table5"} <= set(
        preset_names())
    t3, t4 = load_tests("paper-table3"), load_tests("paper-table4")
    assert len(t3) == 18 and len(t4) == 18
    assert all(len(s.lines) == 1 for s in t3 + t4)
    assert len({s.name for s in t3}) == 18  # the two z 100 Hz rows have distinct names
    z100 = [s for s in t3 if s.lines[0].freq_hz == 100.0 and s.lines[0].z_mg > 0]
    assert sorted(s.lines[0].z_mg for s in z100) == [80.0, 100.0]
    (t5,) = load_tests("paper-table5")
    assert t5.freqs_hz().tolist() == [20.0, 150.0, 300.0]
    np.testing.assert_allclose(abs(t5.targets_si()[2, 1]), 2 * MG_M_S2)
    np.testing.assert_allclose(abs(t5.targets_si()[0, 5]), 0.6)
    (t2,) = load_tests("paper-table2")
    np.testing.assert_allclose(abs(t2.targets_si()[0, 1]), 5e-3, rtol=1e-6)  # 5 mm/s^2


def test_targets_si_carry_phase():
    s = parse_spec({"name": "p", "lines": [{"freq_hz": 10, "rz_mrad_s2": 100,
                                            "rz_phase_deg": 90}]})
    np.testing.assert_allclose(s.targets_si()[0, 5], 0.1j, atol=1e-15)


@pytest.mark.parametrize("data,field", [
    (_with(lines=[{"freq_hz": 0.0, "x_mg": 1}]), "lines.0.freq_hz"),
    (_with(lines=[{"freq_hz": -5.0, "x_mg": 1}]), "lines.0.freq_hz"),
    (_with(lines=[{"freq_hz": float("nan"), "x_mg": 1}]), "lines.0.freq_hz"),
    (_with(lines=[{"freq_hz": 10, "x_mg": -1}]), "lines.0.x_mg"),
    (_with(lines=[{"freq_hz": 10, "ry_mrad_s2": float("nan")}]), "lines.0.ry_mrad_s2"),
    (_with(lines=[{"freq_hz": 10, "z_mg": float("inf")}]), "lines.0.z_mg"),
    (_with(lines=[{"freq_hz": 10}]), "lines.0"),
    (_with(lines=[{"freq_hz": 10, "x_mg": 1}, {"freq_hz": 10.0, "y_mg": 1}]), "lines.1.freq_hz"),
    (_with(lines=[{"freq_hz": 10 + i, "x_mg": 1} for i in range(33)]), "lines"),
    (_with(lines=[]), "lines"),
    (_with(lines=[{"freq_hz": 10, "x_mg": 1, "w_mg": 2}]), "lines.0.w_mg"),
    (_with(lines=[{"freq_hz": 10, "x_mg": 1, "x_phase_deg": 400}]), "lines.0.x_phase_deg"),
    (_with(name=""), "name"),
    (_with(name="has space"), "name"),
    (_with(alarm_pct=20, abort_pct=10), "abort_pct"),
    (_with(alarm_pct=0), "alarm_pct"),
    (_with(ramp_s=0), "ramp_s"),
    (_with(dwell_s=-1), "dwell_s"),
    (_with(identification={"method": "chirp"}), "identification.method"),
    (_with(identification={"level": 0.9}), "identification.level"),
    (_with(iteration={"gain": 0.0}), "iteration.gain"),
    (_with(iteration={"gain": 1.5}), "iteration.gain"),
    (_with(iteration={"count": -1}), "iteration.count"),
    (_with(peak_abort_mg=-3), "peak_abort_mg"),
    (_with(unknown=1), "unknown"),
])
def test_invalid_specs_are_refused_naming_the_field(data, field):
    with pytest.raises(SpecError) as exc:
        parse_spec(data)
    assert exc.value.field == field, str(exc.value)


def test_preset_rows_report_their_index():
    text = ('[defaults]\ndwell_s = 1.0\n[[rows]]\nname = "a"\n'
            'lines = [{freq_hz = 5.0, x_mg = 1.0}]\n'
            '[[rows]]\nname = "b"\nlines = [{freq_hz = 5.0, x_mg = -1.0}]\n')
    with pytest.raises(SpecError) as exc:
        tests_from_toml(text)
    assert exc.value.field == "rows.1.lines.0.x_mg"
    with pytest.raises(SpecError, match="not valid TOML"):
        tests_from_toml("name = ")
    with pytest.raises(SpecError, match="neither a file nor a preset"):
        load_tests("no-such-preset")


def test_rig_checks_band_and_line_budget():
    s = parse_spec({"name": "b", "lines": [{"freq_hz": 3.0, "x_mg": 1},
                                           {"freq_hz": 400.0, "x_mg": 1},
                                           {"freq_hz": 100.0, "x_mg": 1}]})
    issues = check_for_rig(s, [5.0, 300.0], max_lines=2)
    fields = [i.field for i in issues]
    assert fields == ["lines", "lines.0.freq_hz", "lines.1.freq_hz"]
    assert "outside the rig's band [5.0, 300.0]" in issues[1].message


def test_drive_limits_name_the_leg_and_line():
    lim = LegLimits(peak_force_n=40.0, continuous_force_n=16.0, stroke_m=2e-3,
                    max_speed_m_s=0.05)
    freqs = np.array([5.0, 100.0])
    force = np.zeros((2, 6), complex)
    force[1, 2] = 45.0
    targets = np.zeros((2, 6), complex)
    issues = check_drive_limits(freqs, force, targets, np.eye(6), lim)
    assert issues[0].field == "lines.1" and "leg 3" in issues[0].message
    assert "peak force" in issues[0].message
    targets[0, 0] = 3.0  # 3 m/s^2 at 5 Hz: 3 mm of stroke
    issues = check_drive_limits(freqs, np.zeros((2, 6)), targets, np.eye(6), lim)
    assert any("stroke" in i.message and "leg 1" in i.message for i in issues)
