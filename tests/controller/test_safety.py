"""Safety: refusals before motion, aborts that ramp down and record their cause."""

import numpy as np

from microvib.proto import messages as m
from microvib.proto.testspec import parse_spec
from tests.controller.closedloop import END, make_loop, model_frf_msg, run_spec
from tests.controller.fakes import LinearPlant, paper_rig, plant_info

NOMINAL = LinearPlant(paper_rig())


def _spec(**kw):
    base = {"name": "safe", "lines": [{"freq_hz": 50.0, "x_mg": 10.0}], "ramp_s": 0.2,
            "settle_s": 0.3, "dwell_s": 1.0}
    return parse_spec({**base, **kw})


def _start(spec, frf_plant=NOMINAL, plant=None, **settings):
    plc, loop = make_loop(plant, **settings)
    assert plc.command(m.LoadFrf(frf=model_frf_msg(frf_plant, spec.freqs_hz())),
                       loop.k).ok
    r = plc.command(m.LoadTest(spec_json=spec.model_dump_json()), loop.k)
    assert r.ok, r.error
    r = plc.command(m.Start(), loop.k)
    assert r.ok, r.error
    return plc, loop


def _stop_doc(plc):
    docs = [x for x in plc.take_outbox() if isinstance(x, m.RunDoc) and x.kind == "stop"]
    return docs[-1]


def _ends_ramped_down(plc, loop, state, cause):
    assert loop.run_until(lambda: plc.seq.value in END, 30)
    assert plc.seq.value == state, plc.snapshot()
    assert cause in plc.fault_cause
    loop.step(2)
    assert np.all(loop.out == 0.0)
    doc = _stop_doc(plc)
    assert cause in doc.reason and doc.exit_status == ("fault" if state == "FAULT" else "abort")


def test_force_over_the_limit_is_refused_before_motion():
    plc, loop = make_loop()
    spec = _spec(lines=[{"freq_hz": 100.0, "z_mg": 3000.0}])
    assert plc.command(m.LoadFrf(frf=model_frf_msg(NOMINAL, [100.0])), loop.k).ok
    r = plc.command(m.LoadTest(spec_json=spec.model_dump_json()), loop.k)
    assert not r.ok and r.field == "spec.lines.0"
    assert "leg 1" in r.error and "peak force" in r.error and "100 Hz" in r.error
    r = plc.command(m.CheckTest(spec_json=spec.model_dump_json()), loop.k)
    assert not r.ok and r.field == "spec.lines.0"
    assert plc.seq.value == "READY" or plc.seq.value == "IDLE"
    loop.step(10)
    assert loop.max_force == 0.0


def test_stroke_over_the_limit_is_refused():
    plc, loop = make_loop()
    plc.configure(plant_info(stroke_m=0.3e-3))  # a rig with a short stroke
    spec = _spec(lines=[{"freq_hz": 5.0, "x_mg": 90.0}])  # legs move up to 0.48 mm
    assert plc.command(m.LoadFrf(frf=model_frf_msg(NOMINAL, [5.0])), loop.k).ok
    r = plc.command(m.LoadTest(spec_json=spec.model_dump_json()), loop.k)
    assert not r.ok and "stroke" in r.error and r.field == "spec.lines.0"


def test_abort_band():
    spec = _spec(abort_pct=10.0)
    plc, loop = _start(spec, frf_plant=LinearPlant(paper_rig(mass_kg=39 * 1.3)))
    _ends_ramped_down(plc, loop, "ABORTED", "abort band: line 50 Hz axis x")


def test_peak_acceleration_abort():
    plc, loop = _start(_spec(peak_abort_mg=5.0))
    _ends_ramped_down(plc, loop, "ABORTED", "peak acceleration x")


def test_force_saturation_abort_during_iteration():
    # the FRF claims a plant 3x more responsive: F0 is a third of what is needed, and
    # the eq. (15) step to the real need would exceed the actuator limit
    spec = _spec(lines=[{"freq_hz": 100.0, "z_mg": 600.0}], abort_pct=1000.0, alarm_pct=100.0,
                 iteration={"count": 3})
    plc, loop = make_loop()
    msg = model_frf_msg(NOMINAL, [100.0])
    h = np.frombuffer(msg.h_re, "<f8") * 3, np.frombuffer(msg.h_im, "<f8") * 3
    msg = m.FrfMsg(run_uid="x", method="model", freqs_hz=[100.0], h_re=h[0].tobytes(),
                   h_im=h[1].tobytes(), cond=msg.cond)
    assert plc.command(m.LoadFrf(frf=msg), loop.k).ok
    assert plc.command(m.LoadTest(spec_json=spec.model_dump_json()), loop.k).ok
    assert plc.command(m.Start(), loop.k).ok
    _ends_ramped_down(plc, loop, "ABORTED", "force saturation")
    assert loop.max_force <= 45.0


def test_feedback_watchdog_in_emulated_time():
    plc, loop = _start(_spec(dwell_s=5.0))
    loop.seconds(1.0)
    assert plc.seq.value == "RUNNING"
    loop.drop_feedback = True
    k_lost = plc.fb_end  # the last feedback delivered ends here
    assert loop.run_until(lambda: plc.seq.value != "RUNNING", 5)
    k_trip = loop.k
    # allowance: credit window (8 blocks) + 100 ms, plus block granularity
    assert (k_trip - k_lost) / 5000 <= 8 * 250 / 5000 + 0.1 + 2 * 250 / 5000
    _ends_ramped_down(plc, loop, "ABORTED", "feedback watchdog")
    loop.seconds(0.5)
    assert plc.io.value == "SAFEOP"
    loop.drop_feedback = False
    loop.step(loop.w + 1)
    assert plc.io.value == "OP"


def test_invalid_measurement_aborts():
    plc, loop = _start(_spec())
    loop.seconds(0.6)
    loop.valid = False
    _ends_ramped_down(plc, loop, "ABORTED", "measurement invalid")
    assert plc.counters["feedback_invalid"] > 0


def test_estop_latches_fault_until_reset():
    plc, loop = _start(_spec(dwell_s=3.0))
    loop.seconds(0.8)
    r = plc.command(m.EStop(), loop.k)
    assert r.ok
    loop.step(1)  # 10 ms ramp: within one 50 ms block
    loop.step(1)
    assert np.all(loop.out == 0.0)
    _ends_ramped_down(plc, loop, "FAULT", "emergency stop")
    r = plc.command(m.Start(), loop.k)
    assert not r.ok and "FAULT" in r.error
    r = plc.command(m.Reset(), loop.k)
    assert r.ok and plc.seq.value == "READY" and plc.fault_cause == ""
    out = run_spec(plc, loop, _spec(), method=None)
    assert out.state == "DONE"


def test_shell_fault_ramps_down_and_latches():
    plc, loop = _start(_spec(dwell_s=3.0))
    loop.seconds(0.8)
    plc.fault("plant lost (liveliness)", loop.k)
    _ends_ramped_down(plc, loop, "FAULT", "plant lost")
    assert plc.snapshot().fault_cause == "plant lost (liveliness)"


def test_operator_abort_and_stop():
    plc, loop = _start(_spec(dwell_s=3.0))
    loop.seconds(0.8)
    assert plc.command(m.Abort(reason="operator says no"), loop.k).ok
    _ends_ramped_down(plc, loop, "ABORTED", "operator says no")
    assert plc.command(m.Reset(), loop.k).ok
    assert plc.command(m.Start(), loop.k).ok
    loop.seconds(0.8)
    assert plc.command(m.Stop(), loop.k).ok
    assert loop.run_until(lambda: plc.seq.value in END, 5)
    assert plc.seq.value == "DONE" and _stop_doc(plc).exit_status == "success"
