"""The controller core against the emulated rig, in process, under the lab's conditions:
plant_sim's nonlinear Plant with its default noise, per-leg spread, sensor misalignment and
end stops, the DAQ's accel6 reduction of the 12 accelerometer channels, 250-tick blocks,
4 blocks in flight (microvib.bench_ident.SimLoop)."""

import numpy as np
import pytest

from microvib.bench_ident import SimLoop, col_err_pct
from microvib.controller.core.frf import Frf
from microvib.controller.core.ident import stepped_plan
from microvib.plant_sim.core.linear import frf_model
from microvib.plant_sim.rig_file import load_rig
from microvib.proto import messages as m
from microvib.proto.testspec import load_tests, parse_spec
from tests.controller.closedloop import identify, run_spec

RIG = load_rig(None)
NOMINAL = RIG.model_copy(update={"spread": RIG.spread.model_copy(update={"enabled": False})})
STIFF = RIG.model_copy(update={"legs": RIG.legs.model_copy(
    update={"stiffness_n_m": RIG.legs.stiffness_n_m * 1.1})})
LOW = [s for p in ("paper-table3", "paper-table4") for s in load_tests(p)
       if s.lines[0].freq_hz <= 6.0]


def _row(spec, iterations=None, rig=RIG, frf_msg=None):
    loop = SimLoop(rig)
    out = run_spec(loop.plc, loop, spec, iterations=iterations, frf_msg=frf_msg)
    off = out.offaxis().max() if out.offaxis().size else 0.0
    return out, (out.errors().max() if out.errors().size else np.inf), off, loop


@pytest.mark.parametrize("preset", ["paper-table3", "paper-table4"])
def test_paper_single_axis_tables(preset):
    """Every row runs to DONE without end-stop contact or saturation; max error <= 2 %,
    off-axis residual <= 2 % of the target."""
    worst = {}
    for spec in load_tests(preset):
        out, err, off, loop = _row(spec)
        assert out.state == "DONE", (spec.name, out.cause)
        assert loop.endstop_legs == 0 and loop.saturated_legs == 0, spec.name
        worst[spec.name] = (err, off)
    e, o = max(v[0] for v in worst.values()), max(v[1] for v in worst.values())
    print(f"{preset}: max err {e:.4f} %, max off-axis {o:.4f} %")
    assert e <= 2.0 and o <= 2.0, worst


def test_three_iterations_on_the_low_rows():
    """The 5-6 Hz rows (the paper's worst) with --iterate 3: <= 0.5 %."""
    for spec in LOW:
        out, err, off, _loop = _row(spec, iterations=3)
        assert out.state == "DONE" and err <= 0.5 and off <= 2.0, (spec.name, err, off)


def test_paper_table5_six_axes():
    (spec,) = load_tests("paper-table5")
    out, err, _off, _loop = _row(spec)
    assert out.state == "DONE" and len(out.results) == 18
    print(f"paper-table5: max err {err:.4f} %")
    assert err <= 1.0


def _stepped(loop, freqs_hz, **cfg_update):
    cfg = loop.plc._ident_config("stepped")
    cfg = type(cfg)(**{**cfg.__dict__, "freqs_hz": np.asarray(freqs_hz, float), **cfg_update})
    loop.plc.engine.start(stepped_plan(cfg), loop.k)
    assert loop.run_until(lambda: loop.plc.engine.result is not None, 300)
    return loop.plc.engine.result


def test_stepped_excitation_stays_inside_the_stroke():
    """The cause of the 5 Hz failures: at the full level (9 N) a leg moves 1.6 mm of its
    +/-2 mm stroke at 5 Hz and the transients hit the end stops, which wrecks H. The probe
    pass picks a safe amplitude per line: no end stop, H within 0.05 % of the model."""
    ideal = RIG.ideal()
    freqs = [5.0, 6.0, 20.0]
    loop = SimLoop(ideal, true_accel=True)
    frf = _stepped(loop, freqs, settle_ticks=10_000, periods=20)
    amp = np.array(frf.info["amplitude_n"])
    assert loop.endstop_legs == 0
    full = loop.plc._ident_config("stepped").level * 45.0
    assert amp[0] < 0.4 * full and amp[2] == pytest.approx(full)  # stroke-bound at 5 Hz
    err = col_err_pct(frf.h, frf_model(ideal, freqs))
    assert err.max() < 0.05, err.max(axis=(1, 2))
    bad = SimLoop(ideal, true_accel=True)
    frf_full = _stepped(bad, freqs[:1], settle_ticks=10_000, periods=20, jacobian=None)
    assert bad.endstop_legs != 0  # without the probe: end-stop impacts ...
    assert col_err_pct(frf_full.h, frf_model(ideal, freqs[:1])).max() > 10.0  # ... wreck H


def test_multisine_full_frf_on_the_ideal_emulated_rig():
    """>= 60 lines over 5-300 Hz, every element within 0.5 % of frf_model, on the nonlinear
    plant with noise and spread off; much faster than stepped (see microvib bench ident)."""
    ideal = RIG.ideal()
    loop = SimLoop(ideal)
    frf = identify(loop.plc, loop, "multisine")
    assert len(frf.freqs_hz) >= 60 and frf.freqs_hz[0] == 5.0 and frf.freqs_hz[-1] == 300.0
    err = col_err_pct(frf.h, frf_model(ideal, frf.freqs_hz))
    print(f"multisine {len(frf.freqs_hz)} lines: max err {err.max():.3f} % in "
          f"{frf.emulated_s:.1f} s emulated")
    assert err.max() <= 0.5
    assert loop.endstop_legs == 0 and frf.coherence.min() > 0.99


def model_msg(rig, freqs_hz):
    """What `microvib frf-model --json` gives for rig, as a LoadFrf payload."""
    f = np.asarray(freqs_hz, float)
    return Frf(f, frf_model(rig, f), "model").to_msg("model")


def test_ten_percent_stiffer_legs_model_frf_vs_identified():
    """The paper's argument: with the legs 10 % stiffer than nominal, a drive from the
    model FRF of the nominal rig misses the 5-6 Hz lines (error or off-axis residual) by
    far more than a drive from the FRF identified on the rig."""
    model_dev, ident_dev = [], []
    for spec in LOW:
        spec = spec.model_copy(update={"abort_pct": 1000.0, "alarm_pct": 100.0})
        out_m, e_m, o_m, _ = _row(spec, rig=STIFF, frf_msg=model_msg(NOMINAL, spec.freqs_hz()))
        out_i, e_i, o_i, _ = _row(spec, rig=STIFF)
        assert out_m.state == out_i.state == "DONE", (out_m.cause, out_i.cause)
        model_dev.append(max(e_m, o_m))
        ident_dev.append(max(e_i, o_i))
        # eq. (15) is what rescues a model FRF: three Newton steps bring it within 0.5 %
        out_3, e_3, _o3, _ = _row(spec, 3, STIFF, model_msg(NOMINAL, spec.freqs_hz()))
        assert out_3.state == "DONE" and e_3 <= 0.5, (spec.name, e_m, e_3)
    print("10 % stiffer legs, 5-6 Hz rows", [s.name for s in LOW], "\n model FRF worst dev %",
          np.round(model_dev, 2), "\n identified", np.round(ident_dev, 3))
    assert max(model_dev) > 10.0 and min(model_dev) > 2.0
    assert max(ident_dev) < 0.5
    assert min(np.array(model_dev) / np.array(ident_dev)) > 20.0


def test_abort_band_on_the_emulated_rig_ramps_down_with_its_cause():
    """rx 5 Hz from the nominal model FRF on the stiffer rig is 12.8 % high: with a 10 %
    abort band the run ramps down, ends ABORTED naming the line, axis and error, and the
    platform comes to rest."""
    spec = next(s for s in LOW if s.name == "table4-rx-5hz").model_copy(
        update={"abort_pct": 10.0})
    out, _e, _o, loop = _row(spec, rig=STIFF, frf_msg=model_msg(NOMINAL, spec.freqs_hz()))
    assert out.state == "ABORTED"
    assert "abort band: line 5 Hz axis rx: error 12." in out.cause, out.cause
    stop = [x for x in out.outbox if isinstance(x, m.RunDoc) and x.kind == "stop"][-1]
    assert stop.exit_status == "abort" and out.cause in stop.reason
    assert not [x for x in out.outbox if isinstance(x, m.ResultsMsg) and x.final]
    loop.step(2)
    assert np.all(loop.out == 0.0)
    loop.seconds(20.0)
    assert np.abs(loop.plant.accel_true[:250, 3]).max() < 0.01 * 0.4  # rx at rest


def test_force_over_the_limit_refused_before_motion_on_the_emulated_rig():
    """The lab's order: LoadTest, Identify, Start. A test whose drive needs more than the
    45 N peak force (y 10 Hz at 250 mg: ~54 N on a leg) is refused at LoadTest already,
    from the rig's model (PlantInfo.model_*), naming every leg over the limit; once an FRF
    is identified, Start (and LoadTest) refuse it from that FRF, and nothing moves."""
    loop = SimLoop(RIG)
    big = parse_spec({"name": "y10-big", "lines": [{"freq_hz": 10.0, "y_mg": 250.0}]})
    r = loop.command(m.LoadTest(spec_json=big.model_dump_json()))
    assert not r.ok and "model FRF" in r.error and "peak force" in r.error, r.error
    assert len({v["leg"] for v in r.data["violations"]}) >= 2
    small = big.model_copy(update={"lines": [big.lines[0].model_copy(update={"y_mg": 50.0})]})
    assert loop.command(m.LoadTest(spec_json=small.model_dump_json())).ok
    identify(loop.plc, loop, "stepped")
    assert loop.max_force <= big.identification.level * 45.0 + 1e-9  # level * peak force
    loop.plc.spec = big  # as if loaded before the limits were known: Start still refuses
    loop.seconds(1.0)
    loop.max_force = 0.0
    r = loop.command(m.Start())
    assert not r.ok and r.field == "spec.lines.0", r
    assert "peak force" in r.error and "10 Hz" in r.error and "leg " in r.error, r.error
    assert "identified FRF" in r.error
    loop.seconds(2.0)
    assert loop.max_force == 0.0 and loop.plc.seq.value == "READY"
    r = loop.command(m.LoadTest(spec_json=big.model_dump_json()))
    assert not r.ok and "peak force" in r.error


def test_identification_on_a_short_stroke_rig():
    """A rig with +/-0.4 mm of stroke: the stepped probe scales the 5 Hz excitation down
    and identifies without end-stop contact; so does the multisine's probe (without it the
    multisine moved the legs 0.25 mm, beyond half the stroke, and was refused)."""
    short = RIG.model_copy(update={"actuator": RIG.actuator.model_copy(
        update={"stroke_m": 0.4e-3})})
    spec = parse_spec({"name": "s", "lines": [{"freq_hz": 5.0, "x_mg": 10.0}]})
    loop = SimLoop(short)
    assert loop.command(m.LoadTest(spec_json=spec.model_dump_json())).ok
    frf = identify(loop.plc, loop, "stepped")
    assert loop.endstop_legs == 0 and frf.info["max_leg_disp_m"] < 0.15e-3
    loop = SimLoop(short)
    frf = identify(loop.plc, loop, "multisine")
    assert loop.endstop_legs == 0 and frf.info["max_leg_disp_m"] < 0.25 * 0.4e-3
