"""At the paper's test levels (Tables 3-5) the linear and the nonlinear plant agree within
0.5 % in acceleration amplitude; at 5 Hz and 90 mg the nonlinear plant's harmonics are
reported (printed; run pytest -s to see them)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

import microvib.proto
from microvib.plant_sim.core import analysis as an
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import Rig
from microvib.proto.messages import AXES

PRESETS = Path(microvib.proto.__file__).parent / "presets"
MG, MRAD = 9.80665e-3, 1e-3
RAMP, MEASURE = 4000, 6000  # ticks: 0.8 s cosine ramp, 1.2 s measured
LEVER_M = 0.1  # compares rotations with translations: alpha * 0.1 m ~ the plate's edge


def _targets(line: dict) -> np.ndarray:
    t = np.zeros(6)
    for i, ax in enumerate(AXES):
        t[i] = line.get(f"{ax}_mg", 0.0) * MG if i < 3 else line.get(f"{ax}_mrad_s2", 0.0) * MRAD
    return t


def _tests() -> list[tuple[str, dict[float, np.ndarray]]]:
    out = []
    for table in ("paper-table3", "paper-table4"):
        data = tomllib.loads((PRESETS / f"{table}.toml").read_text())
        for row in data["rows"]:
            out.append((row["name"], {ln["freq_hz"]: _targets(ln) for ln in row["lines"]}))
    t5 = tomllib.loads((PRESETS / "paper-table5.toml").read_text())
    out.append(("table5", {ln["freq_hz"]: _targets(ln) for ln in t5["lines"]}))
    return out


def _respond(rig: Rig, lines: dict[float, np.ndarray], kind: str) -> dict[float, np.ndarray]:
    forces = {f: an.line_forces(rig, f, tgt) for f, tgt in lines.items()}
    acc = an.run(Plant(rig, kind), an.synthesize(forces, RAMP + MEASURE, RAMP))
    return {f: an.demodulate(acc, f, RAMP) for f in lines}


TESTS = _tests()


def test_the_presets_hold_all_the_papers_lines() -> None:
    assert len(TESTS) == 18 + 18 + 1 and len(TESTS[-1][1]) == 3


@pytest.mark.parametrize("name,lines", TESTS, ids=[t[0] for t in TESTS])
def test_linear_and_nonlinear_agree_within_half_a_percent(ideal: Rig, name: str,
                                                          lines: dict) -> None:
    lin = _respond(ideal, lines, "linear")
    nonlin = _respond(ideal, lines, "nonlinear")
    scale = np.array([1.0] * 3 + [LEVER_M] * 3)  # rotations as edge accelerations, m/s^2
    for f, tgt in lines.items():
        a_lin, a_nl, t = np.abs(lin[f]) * scale, np.abs(nonlin[f]) * scale, tgt * scale
        # each axis within 0.5 % of its own amplitude, or of the largest target on the line
        # when it is a small off-axis response (the paper's off-axis convention)
        ref = np.maximum(a_lin, np.abs(t).max())
        err = np.abs(a_nl - a_lin) / ref
        assert err.max() < 0.005, (name, f, err)


def test_harmonics_at_5_hz_90_mg_are_reported(ideal: Rig, capsys) -> None:
    lines = {5.0: _targets({"x_mg": 90.0})}
    forces = {5.0: an.line_forces(ideal, 5.0, lines[5.0])}
    acc = an.run(Plant(ideal, "nonlinear"), an.synthesize(forces, 14000, 4000))
    h = an.harmonics(acc, 5.0, 4000, orders=4)  # (order, axis), SI
    op = h / np.array([MG] * 3 + [MRAD] * 3)      # mg, mrad/s^2
    with capsys.disabled():
        print("\nnonlinear plant, x 5 Hz 90 mg: harmonic amplitudes (mg | mrad/s^2)")
        for n, row in enumerate(op, start=1):
            print(f"  {n * 5:>3} Hz  " + "  ".join(f"{ax}={v:9.4f}" for ax, v in zip(AXES, row,
                                                                                    strict=True)))
    assert op[0, 0] == pytest.approx(90.0, rel=0.01)
    # geometric nonlinearity at +/-0.9 mm shows as a small second harmonic...
    assert 1e-4 < op[1, :3].max() < 0.9  # below 1 % of the 90 mg fundamental
    assert op[1].max() > 10 * op[3].max()  # ...and falls off with the order
