"""Pre-motion checks: limits predicted from the rig's model before anything moves.

A spec beyond the actuators is refused at CheckTest / LoadTest (and Identify) from the
model FRF the plant states (PlantInfo.model_m/c/k), naming every violation with its leg,
line, predicted value and limit; nothing moves and no run (recording) begins."""

from __future__ import annotations

import json

import numpy as np
import pytest

from microvib.bench_ident import SimLoop
from microvib.controller.core.frf import Frf
from microvib.controller.core.premotion import RigModel, rig_model
from microvib.master_ui.shell import run_cli
from microvib.master_ui.shell.runner import TestRunner
from microvib.plant_sim.core.linear import linear_model
from microvib.plant_sim.rig_file import load_rig
from microvib.proto import messages as m
from microvib.proto.codec import Codec
from microvib.proto.messages import LegLimits
from microvib.proto.testspec import check_drive_limits, issues_data, issues_text, parse_spec
from tests.controller.fakes import frf_continuous, modes_hz, paper_rig

RIG = load_rig(None)
# y 10 Hz at 250 mg needs ~54 N on legs 3-6 (peak 45 N); x 5 Hz at 400 mg ~96 N and
# 2.2 mm of the 2 mm stroke on legs 1 and 2
BIG = {"name": "big", "lines": [{"freq_hz": 10.0, "y_mg": 250.0},
                                {"freq_hz": 5.0, "x_mg": 400.0}]}


def _runs(outbox: list) -> list[m.RunDoc]:
    return [x for x in outbox if isinstance(x, m.RunDoc)]


def test_model_frf_is_the_textbook_one():
    rig = paper_rig(stiffness_factor=2.0, zeta=0.03, mass_kg=20.0)
    model = RigModel(rig.m, rig.c, rig.k, rig.j)
    f = np.array([3.0, 5.0, 8.0, 50.0])
    np.testing.assert_allclose(model.frf(f), frf_continuous(rig, f), rtol=1e-12)
    freqs, zetas = model.modes()
    np.testing.assert_allclose(freqs, modes_hz(rig), rtol=1e-9)
    np.testing.assert_allclose(zetas, 0.03, rtol=1e-9)


@pytest.mark.integration
def test_plant_info_carries_the_linear_model():
    loop = SimLoop(RIG)
    lm = linear_model(RIG.ideal())
    model = rig_model(loop.info, loop.plc.jacobian)
    assert model is not None
    np.testing.assert_allclose(model.m, lm.m, rtol=1e-9)
    np.testing.assert_allclose(model.k, lm.k, rtol=1e-6, atol=1e-6)
    stated = np.array([x.freq_hz for x in loop.info.modes])
    np.testing.assert_allclose(model.modes()[0], stated, rtol=0.02)  # stated: with spread
    codec = Codec(m.PlantInfo)
    back = codec.decode(codec.encode(loop.info))
    assert back.model_k == loop.info.model_k and len(back.model_m) == 36 * 8
    old = m.PlantInfo(**{f: getattr(loop.info, f) for f in loop.info.__struct_fields__
                         if not f.startswith("model_")})
    assert rig_model(old, loop.plc.jacobian) is None  # a plant that states no model


def test_check_drive_limits_lists_every_violation():
    lim = LegLimits(peak_force_n=40.0, continuous_force_n=16.0, stroke_m=2e-3,
                    max_speed_m_s=0.05)
    freqs = np.array([5.0, 100.0])
    force = np.zeros((2, 6), complex)
    force[1, [0, 2, 4]] = 45.0
    targets = np.zeros((2, 6), complex)
    targets[0, 0] = 3.0  # 3 m/s^2 at 5 Hz: ~3 mm on the legs
    issues = check_drive_limits(freqs, force, targets, np.eye(6), lim, source="model FRF")
    peak = [i for i in issues if i.quantity == "peak force"]
    assert [i.leg for i in peak] == [1, 3, 5] and {i.line for i in peak} == {1}
    assert {i.quantity for i in issues} == {"peak force", "RMS force", "leg stroke",
                                            "leg speed"}
    assert all(i.predicted > i.limit for i in issues)
    text = issues_text(issues)
    assert text.startswith(f"{len(issues)} problems: ") and all(i.message in text
                                                                for i in issues)
    data = issues_data(issues)
    assert data[0]["leg"] == 1 and data[0]["unit"] == "N" and data[0]["source"] == "model FRF"


@pytest.mark.integration
def test_spec_beyond_the_actuators_refused_before_identification():
    """CheckTest and LoadTest refuse from the model FRF, naming every violation (all six
    legs over the peak force, legs 1, 2, 3, 6 over the stroke and speed at 5 Hz, the RMS
    force); nothing moves and no run begins."""
    loop = SimLoop(RIG)
    loop.plc.take_outbox()
    for cmd in (m.CheckTest, m.LoadTest):
        r = loop.command(cmd(spec_json=json.dumps(BIG)))
        assert not r.ok
        found = r.data["violations"]
        assert len(found) >= 2 and r.error.startswith(f"{len(found)} problems")
        assert {v["quantity"] for v in found} == {"peak force", "leg stroke", "leg speed",
                                                  "RMS force"}
        assert {v["leg"] for v in found if v["quantity"] == "peak force"} == set(range(1, 7))
        assert {v["leg"] for v in found if v["quantity"] == "leg stroke"} == {1, 2, 3, 6}
        for v in found:
            assert v["message"] in r.error and v["source"] == "model FRF"
            assert v["predicted"] > v["limit"] and v["line"] in (0, 1)
            assert v["freq_hz"] == BIG["lines"][v["line"]]["freq_hz"]
        assert r.data["predicted"]["test"]["source"] == "model FRF"
    loop.seconds(1.0)
    assert loop.max_force == 0.0 and loop.plc.spec is None
    assert not _runs(loop.plc.take_outbox())


@pytest.mark.integration
def test_load_reply_predicts_drive_and_identification_from_the_model():
    loop = SimLoop(RIG)
    spec = {"name": "ok", "lines": [{"freq_hz": 10.0, "y_mg": 50.0}]}
    r = loop.command(m.CheckTest(spec_json=json.dumps(spec)))
    assert r.ok, r.error
    pred = r.data["predicted"]
    assert pred["source"] == "model FRF"
    assert {"peak_force_n", "rms_force_n", "stroke_m", "speed_m_s"} <= set(pred)
    assert 8.0 < max(pred["peak_force_n"]) < 14.0  # ~10.8 N for 50 mg at 10 Hz
    ident = r.data["predicted_identification"]
    assert ident["method"] == "stepped" and 0 < ident["max_stroke_m"] < 0.5e-3
    assert r.data["frf_fill"] == []  # no FRF yet


@pytest.mark.integration
def test_identify_refused_when_its_own_excitation_is_beyond_the_stroke():
    """On a rig with 20 um of stroke even the probe at 0.1 of the level would hit the end
    stops: Identify is refused naming the probe, and nothing moves."""
    tiny = RIG.model_copy(update={"actuator": RIG.actuator.model_copy(
        update={"stroke_m": 20e-6})})
    loop = SimLoop(tiny)
    loop.plc.take_outbox()
    for method in ("stepped", "multisine"):
        r = loop.command(m.Identify(method=method))
        assert not r.ok and f"{method} probe" in r.error, r.error
        assert all(v["quantity"] == "leg stroke" or v["quantity"] == "leg speed"
                   for v in r.data["violations"])
    loop.seconds(1.0)
    assert loop.max_force == 0.0 and not _runs(loop.plc.take_outbox())


class _Client:
    """A controller client that refuses CheckTest as the controller does."""

    def __init__(self, reply: m.CmdReply) -> None:
        self.reply, self.sent = reply, []

    def send(self, cmd: object, timeout_s: float | None = None) -> m.CmdReply:
        self.sent.append(cmd)
        return self.reply


@pytest.mark.integration
def test_microvib_run_prints_every_violation_before_identification(capsys):
    loop = SimLoop(RIG)
    reply = loop.command(m.CheckTest(spec_json=json.dumps(BIG)))
    client = _Client(reply)
    runner = TestRunner(client, follower=None)  # type: ignore[arg-type]
    out = runner.check(parse_spec(BIG))
    assert out is not None and out.state == "REFUSED"
    assert [type(c).__name__ for c in client.sent] == ["CheckTest"]
    run_cli._print_refusals([out])
    err = capsys.readouterr().err
    assert "big refused before identification" in err
    for v in reply.data["violations"]:
        assert v["message"] in err


@pytest.mark.integration
def test_microvib_run_refuses_with_exit_3(tmp_path):
    """The real CLI on a private lab: exit 3, every violation on stderr, no results."""
    import subprocess
    import sys

    (tmp_path / "big.toml").write_text(
        'name = "big"\n[[lines]]\nfreq_hz = 10.0\ny_mg = 250.0\n'
        '[[lines]]\nfreq_hz = 5.0\nx_mg = 150.0\n')
    out = subprocess.run([sys.executable, "-m", "microvib.cli", "run", "big.toml", "--json",
                          "r.json"], cwd=tmp_path, capture_output=True, text=True, timeout=240)
    assert out.returncode == 3, out.stdout + out.stderr
    assert "refused before identification" in out.stderr
    assert out.stderr.count("model FRF: leg") >= 2
    assert not (tmp_path / "r.json").exists()


SWEEP = {"mode": "sweep", "name": "low", "start_hz": 5.0, "end_hz": 10.0, "rate_oct_min": 12.0,
         "profile": [{"axis": "x", "breakpoints": [{"freq_hz": 5.0, "amp": 1.0}]}]}


@pytest.mark.integration
def test_a_prepared_command_answers_as_an_unprepared_one():
    """Plc.prepare (the shell's preparer thread, away from the realtime task) computes a
    command's predictions; the command given them answers exactly as it would have
    computed them itself: a sweep's Check and Load (its multisine over the band), a line
    test's Check, an Identify, a Start."""
    loop = SimLoop(RIG)
    lines = {"name": "ok", "lines": [{"freq_hz": 10.0, "y_mg": 50.0},
                                     {"freq_hz": 33.3, "rx_mrad_s2": 20.0}]}
    for cmd in (m.CheckTest(spec_json=json.dumps(SWEEP)),
                m.CheckTest(spec_json=json.dumps(lines)),
                m.CheckTest(spec_json=json.dumps(BIG))):
        prepared = loop.plc.prepare(cmd)
        assert prepared is not None and prepared.issues is not None
        assert loop.plc.command(cmd, loop.k, prepared) == loop.command(cmd)
    load = m.LoadTest(spec_json=json.dumps(lines))
    assert loop.plc.command(load, loop.k, loop.plc.prepare(load)).ok
    for method in ("multisine", "stepped"):
        cmd = m.Identify(method=method)
        prepared = loop.plc.prepare(cmd)
        assert prepared is not None and prepared.plan is not None
        assert prepared.ident == loop.plc._ident_issues(prepared.plan[0], method)
    r = loop.plc.command(m.Identify(method="stepped"), loop.k,
                         loop.plc.prepare(m.Identify(method="stepped")))
    assert r.ok, r.error
    assert r.data["predicted"] == loop.command(m.CheckTest(spec_json=json.dumps(lines))) \
        .data["predicted_identification"]


@pytest.mark.integration
def test_a_prepared_command_is_ignored_once_its_inputs_changed():
    """What was prepared is used only while the PLC's plant, FRF, settings and loaded
    test are still those it was computed from: a doctored preparation refuses a good
    test while they are, and is ignored once an FRF was loaded meanwhile."""
    loop = SimLoop(RIG)
    cmd = m.LoadTest(spec_json=json.dumps({"name": "ok",
                                           "lines": [{"freq_hz": 10.0, "y_mg": 50.0}]}))
    prepared = loop.plc.prepare(cmd)
    assert prepared is not None and prepared.issues is not None
    big = loop.plc.prepare(m.CheckTest(spec_json=json.dumps(BIG)))
    assert big is not None and big.issues is not None and big.issues[0]
    prepared.issues = big.issues
    assert not loop.plc.command(cmd, loop.k, prepared).ok
    freqs = np.geomspace(5.0, 300.0, 40)
    frf = Frf(freqs, frf_continuous(paper_rig(), freqs), "model").to_msg("model")
    assert loop.command(m.LoadFrf(frf=frf)).ok
    r = loop.plc.command(cmd, loop.k, prepared)
    assert r.ok, r.error
