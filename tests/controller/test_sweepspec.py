"""SweepSpec (proto/sweepspec.py): static validation, derived quantities, rig checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from microvib.proto.messages import LegLimits
from microvib.proto.sweepspec import (
    SweepSpec,
    check_sweep_drive,
    check_sweep_for_rig,
    interpolate,
    load_any,
    parse_any,
)
from microvib.proto.testspec import MG_M_S2, SpecError, TestSpec
from tests.controller.fakes import LinearPlant, paper_jacobian, paper_rig

BASE = {"mode": "sweep", "name": "s", "start_hz": 5.0, "end_hz": 300.0, "rate_oct_min": 2.0,
        "profile": [{"axis": "x", "breakpoints": [{"freq_hz": 5.0, "amp": 1.0}]}]}
LIMITS = LegLimits(peak_force_n=45.0, continuous_force_n=16.0, stroke_m=2e-3,
                   max_speed_m_s=0.05)


def spec(**kw: object) -> SweepSpec:
    out = parse_any({**BASE, **kw})
    assert isinstance(out, SweepSpec)
    return out


@pytest.mark.parametrize(("change", "field"), [
    ({"end_hz": 4.0}, "end_hz"),
    ({"rate_hz_s": 1.0}, "rate_hz_s"),  # two rates given
    ({"rate_oct_min": None}, "rate_oct_min"),  # none given
    ({"spacing": "lin"}, "rate_oct_min"),  # oct/min needs log
    ({"alarm_db": 2.0, "abort_db": 1.0}, "abort_db"),
    ({"compression": 0.0}, "compression"),
    ({"compression": 1.5}, "compression"),
    ({"direction": "sideways"}, "direction"),
    ({"profile": []}, "profile"),
    ({"profile": [{"axis": "q", "breakpoints": [{"freq_hz": 5.0, "amp": 1.0}]}]},
     "profile.0.axis"),
    ({"profile": [{"axis": "x", "breakpoints": [{"freq_hz": 5.0, "amp": 0.0}]}]},
     "profile.0.breakpoints.0.amp"),
    ({"profile": [{"axis": "x", "breakpoints": [{"freq_hz": 9.0, "amp": 1.0},
                                                 {"freq_hz": 6.0, "amp": 1.0}]}]},
     "breakpoints.1.freq_hz"),
    ({"profile": [{"axis": "x", "breakpoints": [{"freq_hz": 5.0, "amp": 1.0}]},
                  {"axis": "x", "breakpoints": [{"freq_hz": 5.0, "amp": 2.0}]}]},
     "profile.1.axis"),
    ({"identification": {"method": "stepped"}}, "identification.method"),
    ({"extra": 1}, "extra"),
])
def test_static_refusals_name_the_field(change: dict[str, object], field: str) -> None:
    with pytest.raises(SpecError) as exc:
        spec(**change)
    assert field in exc.value.field or field in str(exc.value), (exc.value.field, exc.value)


def test_a_spec_without_mode_is_a_line_test() -> None:
    line = parse_any({"name": "t", "lines": [{"freq_hz": 10.0, "x_mg": 1.0}]})
    assert isinstance(line, TestSpec)
    assert isinstance(parse_any(spec().model_dump_json()), SweepSpec)  # JSON round trip


def test_durations_and_passes() -> None:
    s = spec()
    assert s.pass_s() == pytest.approx(60 * math.log2(60) / 2)
    assert s.passes() == [(5.0, 300.0)]
    ud = spec(direction="up-down", sweeps=2)
    assert ud.passes() == [(5.0, 300.0), (300.0, 5.0)] * 2
    lin = spec(spacing="lin", rate_oct_min=None, rate_hz_s=5.0)
    assert lin.pass_s() == pytest.approx(59.0)
    assert spec(rate_oct_min=None, duration_s=30.0).pass_s() == 30.0


def test_loglog_reference_between_breakpoints_and_flat_outside() -> None:
    s = spec(profile=[{"axis": "y", "breakpoints": [{"freq_hz": 10.0, "amp": 1.0},
                                                     {"freq_hz": 100.0, "amp": 10.0}]},
                      {"axis": "rz", "breakpoints": [{"freq_hz": 5.0, "amp": 3.0}],
                       "phase_deg": 90.0}])
    ref = s.reference_si(np.array([5.0, 10.0, math.sqrt(1000.0), 100.0, 300.0]))
    np.testing.assert_allclose(np.abs(ref[:, 1]) / MG_M_S2,
                               [1.0, 1.0, 10 ** 0.5, 10.0, 10.0], rtol=1e-12)
    np.testing.assert_allclose(ref[:, 5], 3e-3j, rtol=1e-12)
    assert np.all(ref[:, [0, 2, 3, 4]] == 0)
    bp = s.profile[0].breakpoints
    np.testing.assert_allclose(interpolate(bp, np.array([50.0]), "step"), [1.0])


def test_rig_checks_band_and_notching_limit() -> None:
    s = spec(start_hz=2.0, notching={"leg_force_n": [{"freq_hz": 5.0, "amp": 60.0}]})
    issues = check_sweep_for_rig(s, (5.0, 300.0), LIMITS)
    assert {i.field for i in issues} == {"start_hz", "notching.leg_force_n.0.amp"}
    assert all("allowed" in i.message or "band" in i.message for i in issues)


def _h_inv(freqs: np.ndarray) -> np.ndarray:
    return np.linalg.inv(LinearPlant(paper_rig()).frf(freqs))


def test_drive_beyond_the_actuators_is_refused_naming_every_leg() -> None:
    s = spec(profile=[{"axis": "x", "breakpoints": [{"freq_hz": 5.0, "amp": 400.0}]}])
    f = s.grid_hz()
    issues, pred = check_sweep_drive(s, f, _h_inv(f), paper_jacobian(), LIMITS, 0.9, "model")
    quantities = {i.quantity for i in issues}
    assert {"peak force", "leg stroke"} <= quantities
    for iss in issues:
        assert iss.leg is not None and iss.freq_hz is not None
        assert iss.predicted is not None and iss.limit is not None
        assert iss.predicted > iss.limit
        assert f"leg {iss.leg}" in iss.message and "model" in iss.message
    assert max(pred["peak_force_n"]) > 45.0 * 0.9


def test_notching_caps_the_predicted_force() -> None:
    s = spec(profile=[{"axis": "x", "breakpoints": [{"freq_hz": 5.0, "amp": 50.0}]}],
             notching={"leg_force_n": [{"freq_hz": 5.0, "amp": 1.0}]})
    f = s.grid_hz()
    issues, pred = check_sweep_drive(s, f, _h_inv(f), paper_jacobian(), LIMITS, 0.9, "model")
    assert not [i for i in issues if i.quantity == "peak force"]
    assert max(pred["peak_force_n"]) <= 1.0 + 1e-9
    assert pred["notched_hz"] and pred["notched_hz"][0] == pytest.approx(5.0)


@pytest.mark.parametrize("name", ["sweep-5-300-log", "sweep-6axis"])
def test_presets_load(name: str) -> None:
    specs = load_any(name)
    assert all(isinstance(s, SweepSpec) for s in specs)
    if name == "sweep-5-300-log":
        assert [s.profile[0].axis for s in specs if isinstance(s, SweepSpec)] == ["x", "y", "z"]
        assert all(isinstance(s, SweepSpec) and s.rate_oct_min == 2.0 for s in specs)
    else:
        assert len(specs) == 1 and isinstance(specs[0], SweepSpec)
        assert len(specs[0].profile) == 6
