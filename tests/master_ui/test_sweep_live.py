"""The UI's live sweep view (core/sweep_live.py): increments, complete passes, the frame."""

from __future__ import annotations

import pytest

from microvib.master_ui.core.sweep_live import LIVE, SweepLive
from microvib.proto import messages as m
from microvib.proto.sweepspec import SweepSpec

SPEC = SweepSpec.model_validate({
    "mode": "sweep", "name": "s", "start_hz": 10.0, "end_hz": 40.0, "rate_oct_min": 6.0,
    "direction": "up-down",
    "profile": [{"axis": "y", "breakpoints": [{"freq_hz": 10.0, "amp": 2.0}]}]})
MG = 9.80665e-3


def _results(p: int, freqs: list[float], live: bool, notch: float = 1.0) -> m.ResultsMsg:
    lines = [m.LineResult(axis=a, freq_hz=f, target=(2 * MG * notch if a == "y" else 0.0),
                          actual=(2.02 * MG * notch if a == "y" else 1e-5), phase_rad=0.1,
                          error_pct=1.0, offaxis_pct=0.0, status="pass")
             for f in freqs for a in m.AXES]
    return m.ResultsMsg(run_uid="r1", test_name="s", k=100 * len(freqs), iteration=p,
                        lines=lines, final=False,
                        estimator=(LIVE if live else "") + "sweep tracking filter")


def _start(kind: str = "test", spec_json: str = SPEC.model_dump_json()) -> m.RunDoc:
    return m.RunDoc(kind="start", run_uid="r1", k=0, test_name="s", spec_json=spec_json,
                    metadata={"kind": kind})


def test_increments_then_the_complete_pass() -> None:
    live = SweepLive()
    assert live.frame() is None
    assert live.on_run_doc(_start())
    assert live.on_results(_results(0, [10.0, 11.0], True))
    assert live.on_results(_results(0, [12.0], True, notch=0.5))
    (ax,) = live.frame()["axes"]  # type: ignore[index]
    (p,) = ax["passes"]
    assert ax["axis"] == "y" and ax["unit"] == "mg"
    assert p["freq_hz"] == [10.0, 11.0, 12.0]
    assert p["actual"][0] == pytest.approx(2.02) and p["reference"][2] == pytest.approx(2.0)
    assert p["notched"] == [False, False, True] and p["target"][2] == pytest.approx(1.0)
    assert p["alarm"][1][0] == pytest.approx(2.0 * 10 ** (1 / 20))
    # the pass's complete message replaces the increments
    assert live.on_results(_results(0, [10.0, 10.5, 11.0, 12.0], False))
    assert live.frame()["axes"][0]["passes"][0]["freq_hz"] == [10.0, 10.5, 11.0, 12.0]  # type: ignore[index]
    # another run's results, a line test's start: not this view's
    other = _results(0, [10.0], True)
    assert not live.on_results(m.ResultsMsg(**{**{f: getattr(other, f) for f in
                                                 other.__struct_fields__}, "run_uid": "x"}))
    assert not live.on_run_doc(_start("identification"))
    assert live.frame() is not None
    line = '{"name": "t", "lines": [{"freq_hz": 10.0, "x_mg": 1.0}]}'
    assert live.on_run_doc(_start("test", line)) and live.frame() is None


def test_limit_channels_beside_the_axes() -> None:
    import numpy as np

    spec = SweepSpec.model_validate({
        **SPEC.model_dump(), "notching": {
            "leg_force_n": [{"freq_hz": 10.0, "amp": 0.5}],
            "response": [{"channel": "rx", "limit": [{"freq_hz": 10.0, "amp": 2.0}]}]}})
    live = SweepLive()
    assert live.on_run_doc(_start(spec_json=spec.model_dump_json()))
    msg = _results(0, [10.0, 11.0], True)
    extra = m.SweepProfile.of(
        reference=np.zeros((2, 6)), notch=np.ones(2), leg_force_n=np.full((2, 6), 0.2),
        limit_names=["leg_force", "rx"], limit_units=["N", "rad/s^2"],
        limit_value=np.array([[0.25, 1e-3], [0.5, 2.1e-3]]), limit=np.array([[0.5, 2e-3]] * 2),
        live=True)
    assert live.on_results(m.ResultsMsg(**{**{f: getattr(msg, f) for f in
                                             msg.__struct_fields__}, "sweep": extra}))
    force, rx = live.frame()["limits"]  # type: ignore[index]
    assert (force["name"], force["unit"], rx["name"], rx["unit"]) == (
        "leg_force", "N", "rx", "mrad/s^2")
    (p,) = rx["passes"]
    assert p["freq_hz"] == [10.0, 11.0] and p["value"] == pytest.approx([1.0, 2.1])
    assert p["limit"] == pytest.approx([2.0, 2.0]) and p["ratio"][1] == pytest.approx(1.05)
    assert force["passes"][0]["ratio"] == pytest.approx([0.5, 1.0])
