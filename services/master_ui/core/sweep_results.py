"""A sweep's figures for the results JSON and the table, from its "sweep_pass" events.

The controller computes each pass's summary once (controller.core.sweep_profile) and
publishes it as an Event "sweep_pass"; this module only gathers them: per axis swept,
over every pass of every sweep test of the run, the largest |deviation| of the measured
profile from the reference (dB; notched points excluded), the same away from the rig's
modes, the notched bands, and each pass's figures.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


def _worst(values: Sequence[object]) -> float | None:
    nums = [float(v) for v in values if isinstance(v, int | float)]
    return max(nums) if nums else None


def sweep_json(passes: Sequence[tuple[str, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """{axis: {"max_abs_dev_db", "max_abs_dev_db_off_modes", "max_abs_dev_db_notched",
    "notched_bands" [{test, pass, lo_hz, hi_hz, depth_db}], "tests", "passes" and, with
    notching, "max_limit_ratio" {limit channel: largest value / limit}}} from
    (test name, sweep_pass event data) pairs."""
    out: dict[str, dict[str, Any]] = {}
    for test, data in passes:
        axes = data.get("axes", {})
        if not isinstance(axes, dict):
            continue
        bands = [{"test": test, "pass": data.get("pass"), **b}
                 for b in data.get("notched_bands", []) if isinstance(b, dict)]
        for axis, fig in axes.items():
            entry = out.setdefault(axis, {"max_abs_dev_db": None,
                                          "max_abs_dev_db_off_modes": None,
                                          "max_abs_dev_db_notched": None,
                                          "notched_bands": [], "tests": [], "passes": []})
            for key in ("max_abs_dev_db", "max_abs_dev_db_off_modes", "max_abs_dev_db_notched"):
                entry[key] = _worst([entry[key], fig.get(key)])
            entry["notched_bands"].extend(bands)
            for name, ratio in dict(data.get("limit_ratio", {})).items():
                worst = entry.setdefault("max_limit_ratio", {})
                worst[name] = _worst([worst.get(name), ratio])
            if test not in entry["tests"]:
                entry["tests"].append(test)
            entry["passes"].append({
                "test": test, "pass": data.get("pass"), "from_hz": data.get("from_hz"),
                "to_hz": data.get("to_hz"), **fig,
                "cross_axis_db": data.get("cross_axis_db", {}),
                "max_leg_force_n": data.get("max_leg_force_n", []),
                "limit_ratio": data.get("limit_ratio", {}), "status": data.get("status"),
                **({"refine": data["refine"]} if "refine" in data else {})})
    return out


def sweep_statuses(sweep: dict[str, dict[str, Any]]) -> list[str]:
    """Every pass's verdict (the controller's, from its dB bands) over sweep_json's axes."""
    return [str(p["status"]) for e in sweep.values() for p in e["passes"]
            if isinstance(p.get("status"), str)]


def sweep_table(sweep: dict[str, dict[str, Any]]) -> str:
    """The figures as a text table, one row per axis swept."""
    def fmt(x: object) -> str:
        return f"{x:.3f}" if isinstance(x, float) else "-"

    lines = [f"{'axis':<5}{'max |dev| dB':>14}{'off modes dB':>14}{'notched bands':>16}"]
    for axis, e in sweep.items():
        bands = ", ".join(f"{b['lo_hz']:.4g}-{b['hi_hz']:.4g} Hz ({b['depth_db']:.1f} dB)"
                          for b in e["notched_bands"]) or "none"
        lines.append(f"{axis:<5}{fmt(e['max_abs_dev_db']):>14}"
                     f"{fmt(e['max_abs_dev_db_off_modes']):>14}  {bands}")
    return "\n".join(lines)
