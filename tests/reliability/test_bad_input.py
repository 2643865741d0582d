"""Bad test specifications and rig files: each refused with a message naming the field, and
nothing moves.

- 41 invalid specs (every field out of range, wrong types, missing keys, NaN and inf, an
  unknown axis, duplicate lines, too many lines) through `microvib run SPEC` (exit code 2,
  the field in stderr, no lab started), and the same plus two that only the rig can refuse
  (outside its band) through the LoadTest command of a running lab (CmdReply.field, sequencer
  state, emulated clock and drive stream unchanged).
- 37 invalid rig files through `microvib rig check FILE` (exit code 1, the field in stderr).
A few of each also through a real `python -m microvib` process.
"""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from microvib.cli import main as microvib
from microvib.plant_sim.core import toml_out
from microvib.plant_sim.rig_file import PAPER_RIG
from microvib.proto import messages as m
from microvib.proto.testspec import load_tests
from tests.reliability.kit import command, lab_options, running_lab

NAN, INF = math.nan, math.inf
Mut = Callable[[dict[str, Any]], Any]


def _set(path: str, value: Any) -> Mut:
    """A mutation setting (or, with value DELETE, removing) the dotted path."""
    def mut(d: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        node: Any = d
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node[p]
        if value is DELETE:
            del node[int(last) if isinstance(node, list) else last]
        elif isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return mut


DELETE = object()
LINE = {"freq_hz": 40.0, "x_mg": 1.0}

# (id, mutation, the field the refusal must name)
SPEC_CASES: list[tuple[str, Mut, str]] = [
    ("name-empty", _set("name", ""), "name"),
    ("name-spaces", _set("name", "my test"), "name"),
    ("name-missing", _set("name", DELETE), "name"),
    ("lines-missing", _set("lines", DELETE), "lines"),
    ("lines-empty", _set("lines", []), "lines"),
    ("lines-too-many", _set("lines", [{"freq_hz": 5.0 + i, "x_mg": 1.0} for i in range(33)]),
     "lines"),
    ("lines-duplicate", _set("lines", [LINE, {"freq_hz": 40.0, "y_mg": 2.0}]),
     "lines.1.freq_hz"),
    ("lines-table", _set("lines", {"freq_hz": 40.0}), "lines"),
    ("freq-zero", _set("lines.0.freq_hz", 0.0), "lines.0.freq_hz"),
    ("freq-negative", _set("lines.0.freq_hz", -20.0), "lines.0.freq_hz"),
    ("freq-nan", _set("lines.0.freq_hz", NAN), "lines.0.freq_hz"),
    ("freq-inf", _set("lines.1.freq_hz", INF), "lines.1.freq_hz"),
    ("freq-above-fs", _set("lines.0.freq_hz", 6000.0), "lines.0.freq_hz"),
    ("freq-string", _set("lines.0.freq_hz", "twenty"), "lines.0.freq_hz"),
    ("freq-missing", _set("lines.2.freq_hz", DELETE), "lines.2.freq_hz"),
    ("axis-unknown", _set("lines.0.w_mg", 1.0), "lines.0.w_mg"),
    ("amp-negative", _set("lines.0.x_mg", -1.0), "lines.0.x_mg"),
    ("amp-nan", _set("lines.1.rx_mrad_s2", NAN), "lines.1.rx_mrad_s2"),
    ("amp-inf", _set("lines.2.z_mg", INF), "lines.2.z_mg"),
    ("amp-huge", _set("lines.0.y_mg", 1e7), "lines.0.y_mg"),
    ("amp-list", _set("lines.0.y_mg", [1.0]), "lines.0.y_mg"),
    ("targets-all-zero", _set("lines", [{"freq_hz": 40.0}]), "lines.0"),
    ("phase-400", _set("lines.0.x_phase_deg", 400.0), "lines.0.x_phase_deg"),
    ("phase-nan", _set("lines.0.ry_phase_deg", NAN), "lines.0.ry_phase_deg"),
    ("alarm-zero", _set("alarm_pct", 0.0), "alarm_pct"),
    ("alarm-150", _set("alarm_pct", 150.0), "alarm_pct"),
    ("abort-below-alarm", _set("abort_pct", 2.0), "abort_pct"),
    ("abort-nan", _set("abort_pct", NAN), "abort_pct"),
    ("ramp-zero", _set("ramp_s", 0.0), "ramp_s"),
    ("settle-negative", _set("settle_s", -1.0), "settle_s"),
    ("dwell-inf", _set("dwell_s", INF), "dwell_s"),
    ("dwell-string", _set("dwell_s", "long"), "dwell_s"),
    ("ident-method", _set("identification.method", "magic"), "identification.method"),
    ("ident-level", _set("identification.level", 0.9), "identification.level"),
    ("ident-periods", _set("identification.periods", 0), "identification.periods"),
    ("ident-unknown", _set("identification.speed", 2), "identification.speed"),
    ("iter-count", _set("iteration.count", 21), "iteration.count"),
    ("iter-gain", _set("iteration.gain", 0.0), "iteration.gain"),
    ("iter-fraction", _set("iteration.count", 1.5), "iteration.count"),
    ("peak-negative", _set("peak_abort_mg", -5.0), "peak_abort_mg"),
    ("unknown-key", _set("speed", 3), "speed"),
]
# Valid on their own; the rig refuses them (its band is 5-300 Hz).
RIG_DEPENDENT: list[tuple[str, Mut, str]] = [
    ("freq-above-band", _set("lines.2.freq_hz", 400.0), "lines.2.freq_hz"),
    ("freq-below-band", _set("lines.0.freq_hz", 2.0), "lines.0.freq_hz"),
]


def _base_spec() -> dict[str, Any]:
    spec = json.loads(load_tests("paper-table5")[0].model_dump_json(exclude_none=True))
    spec["name"] = "bad-input"
    return spec


def _spec(mut: Mut) -> dict[str, Any]:
    d = copy.deepcopy(_base_spec())
    mut(d)
    return d


@pytest.mark.parametrize(("case", "mut", "field"), SPEC_CASES, ids=[c[0] for c in SPEC_CASES])
def test_microvib_run_refuses_a_bad_spec_naming_the_field(
        case: str, mut: Mut, field: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / f"{case}.toml"
    path.write_text(toml_out.dumps(_spec(mut)))
    code = microvib(["run", str(path), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"microvib run: {field}: " in err, err


def test_microvib_run_refuses_bad_toml_and_bad_preset_rows(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "syntax.toml").write_text("name = 'x'\nlines = [ {freq_hz = 10\n")
    good = {"name": "a", "lines": [LINE]}
    preset = {"defaults": {"dwell_s": 1.0},
              "rows": [good, {"name": "b", "lines": [{"freq_hz": -1.0, "x_mg": 1.0}]}]}
    (tmp_path / "rows.toml").write_text(toml_out.dumps(preset))
    (tmp_path / "names.toml").write_text(toml_out.dumps({"rows": [good, good]}))
    for name, text in (("syntax", "not valid TOML"), ("rows", "rows.1.lines.0.freq_hz: "),
                       ("names", "rows.1.name: duplicate test name")):
        assert microvib(["run", str(tmp_path / f"{name}.toml"), "--quiet"]) == 2
        assert text in capsys.readouterr().err


def _rig() -> dict[str, Any]:
    return tomllib.loads(PAPER_RIG.read_text())


def _geometry_explicit(n: int) -> Mut:
    def mut(d: dict[str, Any]) -> None:
        d["geometry"] = {"top_joints_m": [[0.1, 0.01 * i, -0.04] for i in range(n)],
                         "base_joints_m": [[0.2, 0.01 * i, -0.22] for i in range(6)]}
    return mut


def _both_geometries(d: dict[str, Any]) -> None:
    d["geometry"]["top_joints_m"] = [[0.1, 0.0, -0.04]] * 6
    d["geometry"]["base_joints_m"] = [[0.2, 0.0, -0.22]] * 6


def _one_accelerometer(d: dict[str, Any]) -> None:
    d["sensors"]["accelerometers"] = d["sensors"]["accelerometers"][:1]


def _unloading_both(d: dict[str, Any]) -> None:
    d["unloading"]["points_m"] = [[0.1, 0.0, 0.0]]


def _parallel_legs(d: dict[str, Any]) -> None:  # every leg vertical: no x, y, rz stiffness
    ring = [[0.1 * math.cos(a), 0.1 * math.sin(a)] for a in (0, 1, 2, 3, 4, 5)]
    d["geometry"] = {"top_joints_m": [[x, y, -0.04] for x, y in ring],
                     "base_joints_m": [[x, y, -0.22] for x, y in ring]}


RIG_CASES: list[tuple[str, Mut, str]] = [
    ("name", _set("name", "bad name!"), "name"),
    ("seed-negative", _set("seed", -1), "seed"),
    ("seed-string", _set("seed", "x"), "seed"),
    ("gravity-nan", _set("gravity_m_s2", NAN), "gravity_m_s2"),
    ("gravity-40", _set("gravity_m_s2", 40.0), "gravity_m_s2"),
    ("band-reversed", _set("band_hz", [300.0, 5.0]), "band_hz"),
    ("band-inf", _set("band_hz", [5.0, INF]), "band_hz.1"),
    ("band-nyquist", _set("band_hz", [5.0, 3000.0]), "band_hz"),
    ("geometry-both", _both_geometries, "geometry"),
    ("geometry-missing", _set("geometry", DELETE), "geometry"),
    ("geometry-5-joints", _geometry_explicit(5), "geometry.top_joints_m.5"),
    ("geometry-singular", _parallel_legs, "geometry"),
    ("top-radius-zero", _set("geometry.generated.top_radius_m", 0.0),
     "geometry.generated.top_radius_m"),
    ("top-radius-mm", _set("geometry.generated.top_radius_m", 117.3),
     "geometry.generated.top_radius_m"),
    ("base-z-zero", _set("geometry.generated.base_z_m", 0.0), "geometry.generated.base_z_m"),
    ("pair-centre-nan", _set("geometry.generated.base_pair_centres_deg", [NAN, 120.0, 240.0]),
     "geometry.generated.base_pair_centres_deg.0"),
    ("mass-negative", _set("body.mass_kg", -1.0), "body.mass_kg"),
    ("mass-string", _set("body.mass_kg", "heavy"), "body.mass_kg"),
    ("com-nan", _set("body.com_m", [NAN, 0.0, 0.0]), "body.com_m.0"),
    ("com-inf", _set("body.com_m", [0.0, INF, 0.0]), "body.com_m.1"),
    ("com-two", _set("body.com_m", [0.0, 0.0]), "body.com_m.2"),
    ("inertia-asymmetric", _set("body.inertia_com_kg_m2", [[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]),
     "body"),
    ("inertia-indefinite", _set("body.inertia_com_kg_m2", [[1, 0, 0], [0, -1, 0], [0, 0, 1]]),
     "body"),
    ("body-unknown", _set("body.colour", "blue"), "body.colour"),
    ("leg-stiffness-zero", _set("legs.stiffness_n_m", 0.0), "legs.stiffness_n_m"),
    ("leg-damping-inf", _set("legs.damping_n_s_m", INF), "legs.damping_n_s_m"),
    ("legs-missing", _set("legs", DELETE), "legs"),
    ("unloading-both", _unloading_both, "unloading"),
    ("peak-below-continuous", _set("actuator.peak_force_n", 10.0), "actuator"),
    ("stroke-1m", _set("actuator.stroke_m", 1.0), "actuator.stroke_m"),
    ("watchdog-zero", _set("actuator.watchdog_s", 0.0), "actuator.watchdog_s"),
    ("accelerometers-none", _set("sensors.accelerometers", []), "sensors.accelerometers"),
    ("accelerometer-nan", _set("sensors.accelerometers.0.position_m", [NAN, 0.0, 0.0]),
     "sensors.accelerometers.0.position_m.0"),
    ("axis-not-unit", _set("sensors.accelerometers.1.axes", [[2.0, 0.0, 0.0]]),
     "sensors.accelerometers.1"),
    ("accelerometer-duplicate", _set("sensors.accelerometers.1.name", "A1"), "sensors"),
    ("too-few-channels", _one_accelerometer, "sensors.accelerometers"),
    ("adc-bits", _set("sensors.adc_bits", 4), "sensors.adc_bits"),
    ("spread-0.9", _set("spread.stiffness_rel", 0.9), "spread.stiffness_rel"),
]


@pytest.mark.parametrize(("case", "mut", "field"), RIG_CASES, ids=[c[0] for c in RIG_CASES])
def test_rig_check_refuses_a_bad_rig_naming_the_field(
        case: str, mut: Mut, field: str, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    d = _rig()
    mut(d)
    path = tmp_path / f"{case}.toml"
    path.write_text(toml_out.dumps(d))
    code = microvib(["rig", "check", str(path)])
    err = capsys.readouterr().err
    assert code == 1, err
    assert f"{path}: {field}: " in err, err


def test_real_cli_processes_refuse_a_bad_spec_and_a_bad_rig(tmp_path: Path) -> None:
    spec, rig = tmp_path / "spec.toml", tmp_path / "rig.toml"
    spec.write_text(toml_out.dumps(_spec(_set("lines.0.x_mg", NAN))))
    d = _rig()
    d["body"]["com_m"] = [NAN, 0.0, 0.0]
    rig.write_text(toml_out.dumps(d))
    for argv, code, text in ((["run", str(spec)], 2, "lines.0.x_mg: Input should be a finite"),
                             (["rig", "check", str(rig)], 1, "body.com_m.0: Input should be "
                                                              "a finite")):
        p = subprocess.run([sys.executable, "-m", "microvib", *argv], capture_output=True,
                           text=True, timeout=60)
        assert p.returncode == code and text in p.stderr, p.stderr


@pytest.mark.integration
def test_load_test_refuses_every_bad_spec_naming_the_field_and_nothing_moves(
        tmp_path: Path) -> None:
    with running_lab(lab_options(tmp_path, "bi")) as (lab, obs):
        obs.wait_op()
        st0, n_drive = obs.status(), obs.count("drive")
        refused = 0
        for case, mut, field in SPEC_CASES + RIG_DEPENDENT:
            text = json.dumps(_spec(mut))  # NaN and inf as JSON's NaN / Infinity
            for cmd in (m.LoadTest(spec_json=text),
                        m.CheckTest(spec_json=text)):
                reply = command(lab, cmd)
                assert not reply.ok and reply.error, (case, reply)
                assert reply.field == f"spec.{field}", (case, reply.field, reply.error)
                assert reply.state == st0.sequencer_state
                refused += 1
        assert refused == 2 * (len(SPEC_CASES) + len(RIG_DEPENDENT))
        good = command(lab, m.LoadTest(spec_json=json.dumps(_base_spec())))
        assert good.ok, good  # the lab still takes a valid spec (and nothing moved so far)
        st = obs.status()
        assert st.k == st0.k and obs.count("drive") == n_drive
        assert st.counters.get("refused", 0) - st0.counters.get("refused", 0) == refused
