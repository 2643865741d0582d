"""The sweep's figures for the results JSON (core/sweep_results.py) and its report part."""

from __future__ import annotations

import numpy as np

from microvib.master_ui.core.sweep_results import sweep_json, sweep_table
from microvib.master_ui.report_sweep import sweep_section


def _pass(p: int, dev: float, off: float, bands: list[dict[str, float]]) -> dict[str, object]:
    return {"pass": p, "from_hz": 5.0, "to_hz": 300.0,
            "axes": {"x": {"max_abs_dev_db": dev, "max_abs_dev_db_off_modes": off,
                           "max_abs_dev_db_notched": None, "points": 10}},
            "notched_bands": bands, "cross_axis_db": {"y": -40.0}, "max_leg_force_n": [1.0] * 6}


def test_worst_over_passes_and_every_notched_band() -> None:
    band = {"lo_hz": 6.0, "hi_hz": 9.0, "depth_db": -4.0}
    out = sweep_json([("a", _pass(0, 0.2, 0.1, [])), ("a", _pass(1, 0.4, 0.05, [band])),
                      ("b", {"pass": 0, "from_hz": 5.0, "to_hz": 300.0})])  # aborted: no axes
    x = out["x"]
    assert x["max_abs_dev_db"] == 0.4 and x["max_abs_dev_db_off_modes"] == 0.1
    assert x["max_abs_dev_db_notched"] is None
    assert x["notched_bands"] == [{"test": "a", "pass": 1, **band}]
    assert x["tests"] == ["a"] and len(x["passes"]) == 2
    text = sweep_table(out)
    assert "0.400" in text and "6-9 Hz (-4.0 dB)" in text


def test_report_section_draws_every_pass() -> None:
    f = np.geomspace(5.0, 50.0, 40)
    amp = np.zeros((40, 6))
    amp[:, 0] = 9.80665e-3
    prof = {"pass": 0, "from_hz": 5.0, "to_hz": 50.0, "freq_hz": f, "target": amp,
            "actual": amp * 1.01, "phase_rad": np.zeros((40, 6)),
            "summary": {**_pass(0, 0.1, 0.1, [{"lo_hz": 8.0, "hi_hz": 9.0,
                                                 "depth_db": -2.0}]),
                        "mode_zones_hz": [[1.5, 1.8]]}}
    spec = {"mode": "sweep", "name": "s", "start_hz": 5.0, "end_hz": 50.0,
            "rate_oct_min": 2.0,
            "profile": [{"axis": "x", "breakpoints": [{"freq_hz": 5.0, "amp": 1.0}]}]}
    parts = sweep_section([prof, {**prof, "pass": 1}], spec, "s")
    assert sum('alt="sweep profile"' in p for p in parts) == 2
    assert "8-9 Hz (-2.0 dB)" in parts[0] and "compression 0.5" in parts[1]
    assert sweep_section([prof], {"name": "line test"}, "s") == []
