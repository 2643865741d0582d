"""The paper's Section 3.2 co-simulation: acceptance on Table 2, helpers, and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from numpy.testing import assert_allclose

from microvib.plant_sim import cosim_cli
from microvib.plant_sim.core import cosim
from microvib.plant_sim.rig_file import load_rig
from tests.plant_sim.test_inverse_dynamics import other_rig


def _worst(lines: list[cosim.CosimLine]) -> dict[str, float]:
    return {name: max(float(line.errors[name].max()) for line in lines)
            for name in ("plant", "mujoco")}


def test_table2_within_one_percent_on_both_engines() -> None:
    lines = cosim.run_table2(load_rig(None))
    assert [line.freq_hz for line in lines] == [40.0, 60.0, 120.0]
    _, accel = cosim.table2_lines()
    assert_allclose([line.target for line in lines], accel)
    worst = _worst(lines)
    assert worst["plant"] < 0.01 and worst["mujoco"] < 0.01, worst
    # with the amplifier pre-compensated both engines land far inside the tolerance
    assert worst["plant"] < 1e-3 and worst["mujoco"] < 1e-3, worst


def test_bare_eq9_forces_lose_the_amplifier_lag() -> None:
    lines = cosim.run_table2(load_rig(None), compensate_amplifier=False)
    at_120 = lines[2].measured["plant"] / lines[2].target
    lag = 1.0 / np.sqrt(1.0 + (120.0 / 1000.0) ** 2)
    assert_allclose(at_120, lag, rtol=1.5e-3)


def test_table2_on_another_rig() -> None:
    worst = _worst(cosim.run_table2(other_rig()))
    assert worst["plant"] < 0.01 and worst["mujoco"] < 0.01, worst


def test_judged_errors_use_the_largest_target_for_small_axes() -> None:
    target = np.array([1.0, 5.0, 0.4, 0.03, 0.002, 0.08])
    measured = target * 1.02
    err = cosim.judged_errors(target, measured)
    # x 1.0 and y 5.0 at 2 %; z 0.4 < 0.5 judged against 5.0; ry 0.002 < 0.008 against 0.08
    assert_allclose(err, [0.02, 0.02, 0.02 * 0.4 / 5.0, 0.02, 0.02 * 0.002 / 0.08, 0.02])


@pytest.mark.parametrize(("freq", "ticks"), [(40.0, 125), (60.0, 250), (120.0, 125),
                                              (37.0, 5000)])
def test_windows_span_whole_periods(freq: float, ticks: int) -> None:
    n = cosim.periods_ticks(freq, 5000.0, 1000)
    assert n >= 1000 and n % ticks == 0
    assert cosim.periods_ticks(freq, 5000.0, 1) >= 2 * 5000.0 / freq - 1e-9


def test_demodulation_rejects_dc_and_harmonics() -> None:
    fs, f = 5000.0, 60.0
    n = cosim.periods_ticks(f, fs, 1000)
    k = np.arange(300, 300 + n)
    t = k / fs
    x = 0.7 * np.cos(2 * np.pi * f * t + 0.3) + 5.0 + 2.0 * np.sin(2 * np.pi * 3 * f * t)
    got = cosim.demodulate(x[:, None], f, 300, fs)
    assert_allclose(got, [0.7 * np.exp(0.3j)], rtol=1e-12)


def test_cosine_ramp_in() -> None:
    out = cosim.synthesise(np.full(6, 2.0 + 0j), 50.0, 0, 300, 5000.0, 100)
    assert_allclose(out[0], 0.0, atol=1e-15)
    assert_allclose(out[200], 2.0 * np.cos(2 * np.pi * 50.0 * 200 / 5000.0))
    assert np.all(np.abs(out[:100]) <= 2.0)


def test_cli_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert cosim_cli.command("cosim", ["--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rows = doc["lines"]
    assert len(rows) == 18 and doc["pass"] is True
    assert {"freq_hz", "axis", "target", "plant", "mujoco", "unit"} <= set(rows[0])
    assert [r["axis"] for r in rows[:6]] == ["x", "y", "z", "rx", "ry", "rz"]
    assert {r["unit"] for r in rows[:3]} == {"m/s^2"} and rows[5]["unit"] == "rad/s^2"
    assert rows[0]["target"] == pytest.approx(1e-3) and rows[5]["target"] == 0.08
    for r in rows:
        assert r["plant"] == pytest.approx(r["target"], rel=0.01)
        assert r["mujoco"] == pytest.approx(r["target"], rel=0.01)


def test_cli_table_and_errors(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    assert cosim_cli.command("cosim", ["--no-amplifier-compensation"]) == 0
    out = capsys.readouterr().out
    assert "not compensated" in out and "PASS" in out and out.count("rad/s^2") == 9
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n')
    assert cosim_cli.command("cosim", ["--rig", str(bad)]) == 2
    assert cosim_cli.command("cosim", ["--bogus"]) == 2
