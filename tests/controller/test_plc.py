"""The PLC as the shell sees it: lifecycle, command replies, documents, determinism."""

import numpy as np
import pytest

from microvib.controller.core.plc import Plc
from microvib.controller.core.settings import PlcSettings
from microvib.proto import messages as m
from microvib.proto.testspec import load_tests, parse_spec
from tests.controller.closedloop import make_loop, model_frf_msg, run_spec
from tests.controller.fakes import LinearPlant, Loop, paper_rig, plant_info

SPEC = parse_spec({"name": "p", "lines": [{"freq_hz": 40.0, "x_mg": 5.0, "rz_mrad_s2": 300},
                                          {"freq_hz": 120.0, "z_mg": 2.0}],
                   "ramp_s": 0.2, "settle_s": 0.4, "dwell_s": 1.0})
NOMINAL = LinearPlant(paper_rig())


def test_io_lifecycle_outputs_zero_until_op():
    plc = Plc(PlcSettings(), 250)
    loop = Loop(plc, NOMINAL, 250, 3)
    assert (plc.runtime.value, plc.io.value) == ("CONFIG", "INIT")
    r = plc.command(m.Identify(), 0)
    assert not r.ok and "CONFIG" in r.error
    loop.step(5)
    assert plc.io.value == "INIT" and loop.max_force == 0.0
    plc.configure(plant_info())
    assert (plc.runtime.value, plc.io.value) == ("RUN", "PREOP")
    out = np.ones((250, 6))
    plc.drive(loop.k, out)  # process data runs, but no feedback yet: outputs held at zero
    assert plc.io.value == "SAFEOP" and np.all(out == 0.0)
    r = plc.command(m.Identify(), loop.k)
    assert not r.ok and "SAFEOP" in r.error
    plc.feedback(loop.k, np.zeros((250, 6)), True)
    assert plc.io.value == "OP"
    kinds = [e.data.get("to") for e in plc.take_outbox() if isinstance(e, m.Event)]
    assert kinds == ["RUN", "PREOP", "SAFEOP", "OP"]


def test_bad_jacobian_is_refused():
    plc = Plc(PlcSettings(), 250)
    info = plant_info()
    bad = m.PlantInfo(**{**{f: getattr(info, f) for f in info.__struct_fields__},
                         "jacobian": np.zeros(36).tobytes()})
    plc.configure(bad)
    assert plc.runtime.value == "CONFIG"
    assert any(isinstance(e, m.Event) and e.kind == "config_refused" for e in plc.take_outbox())


@pytest.mark.parametrize("cmd,field,text", [
    (m.LoadTest(spec_json="{not json"), "spec", "JSON"),
    (m.LoadTest(spec_json='{"name": "a", "lines": [{"freq_hz": 400, "x_mg": 1}]}'),
     "spec.lines.0.freq_hz", "outside the rig's band"),
    (m.LoadTest(spec_json='{"name": "a", "lines": [{"freq_hz": 10, "x_mg": -1}]}'),
     "spec.lines.0.x_mg", "greater than or equal"),
    (m.Start(), "spec", "no test loaded"),
    (m.Abort(), "", "nothing to abort"),
    (m.Stop(), "", "nothing to stop"),
    (m.GetFrf(), "", "no FRF"),
    (m.StepTicks(n_ticks=10), "cmd", "shell"),
    (m.LoadFrf(frf=m.FrfMsg(run_uid="", method="x", freqs_hz=[10.0],
                                      h_re=b"123", h_im=b"", cond=b"")), "frf.h_re", "bytes"),
])
def test_refusals_are_explicit(cmd, field, text):
    plc, loop = make_loop()
    r = plc.command(cmd, loop.k)
    assert not r.ok and r.field == field and text in r.error, r
    assert plc.counters["refused"] == 1


def test_status_and_documents_of_a_run():
    plc, loop = make_loop()
    assert plc.command(m.LoadFrf(frf=model_frf_msg(NOMINAL, [40.0, 120.0])),
                       loop.k).ok
    out = run_spec(plc, loop, SPEC, method=None)
    assert out.state == "DONE" and len(out.results) == 12
    st = plc.command(m.GetStatus(), loop.k).data
    assert st["sequencer_state"] == "DONE" and st["io_state"] == "OP"
    assert {"phase", "progress", "fault_cause", "counters", "test_name"} <= set(st)
    docs = [x for x in out.outbox if isinstance(x, m.RunDoc)]
    assert [d.kind for d in docs] == ["start", "stop"]
    assert docs[0].metadata["lines_hz"] == [40.0, 120.0]
    assert parse_spec(docs[0].spec_json) == SPEC
    assert docs[0].run_uid == docs[1].run_uid and docs[1].exit_status == "success"
    frf = plc.command(m.GetFrf(), loop.k).data["frf"]
    assert isinstance(frf, m.FrfMsg) and frf.freqs_hz == [40.0, 120.0]
    states = [e.data["to"] for e in out.outbox if isinstance(e, m.Event)
              and e.kind == "sequencer_state"]
    assert states == ["RAMP_UP", "RUNNING", "RAMP_DOWN", "DONE"]


def test_identification_run_publishes_its_frf_and_documents():
    plc, loop = make_loop()
    assert plc.command(m.LoadTest(spec_json=SPEC.model_dump_json()), loop.k).ok
    r = plc.command(m.Identify(method="stepped"), loop.k)
    assert r.ok and r.data["lines_hz"] == [40.0, 120.0]
    assert loop.run_until(lambda: plc.seq.value == "READY", 200)
    out = plc.take_outbox()
    frfs = [x for x in out if isinstance(x, m.FrfMsg)]
    docs = [x for x in out if isinstance(x, m.RunDoc)]
    assert len(frfs) == 1 and frfs[0].run_uid == docs[0].run_uid
    assert docs[0].metadata["kind"] == "identification" and docs[1].exit_status == "success"


def test_frf_interpolated_to_test_lines():
    plc, loop = make_loop()
    grid = np.arange(30.0, 131.0, 1.0)
    assert plc.command(m.LoadFrf(frf=model_frf_msg(NOMINAL, grid)), loop.k).ok
    spec = parse_spec({**SPEC.model_dump(), "lines": [{"freq_hz": 40.5, "x_mg": 5.0}]})
    out = run_spec(plc, loop, spec, method=None)
    assert out.state == "DONE" and out.errors().max() < 1.0


def test_runs_are_deterministic():
    def once():
        plc, loop = make_loop(LinearPlant(paper_rig(), noise_m_s2=1e-3, seed=5))
        assert plc.command(m.LoadFrf(frf=model_frf_msg(NOMINAL, [40.0, 120.0])),
                           loop.k).ok
        return run_spec(plc, loop, SPEC, method=None)
    a, b = once(), once()
    assert a.results == b.results
    assert [d.run_uid for d in a.outbox if isinstance(d, m.RunDoc)] == \
           [d.run_uid for d in b.outbox if isinstance(d, m.RunDoc)]


def test_missing_feedback_blocks_are_counted_and_survived():
    plc, loop = make_loop()
    assert plc.command(m.LoadFrf(frf=model_frf_msg(NOMINAL, [40.0, 120.0])),
                       loop.k).ok
    assert plc.command(m.LoadTest(spec_json=SPEC.model_dump_json()), loop.k).ok
    assert plc.command(m.Start(), loop.k).ok
    loop.seconds(0.8)
    loop.drop_feedback = True
    loop.step(1)
    loop.drop_feedback = False
    plc.feedback_missing(loop.k - loop.w * loop.b)
    assert loop.run_until(lambda: plc.seq.value == "DONE", 10)
    assert plc.counters["feedback_missing"] == 1


def test_table3_row_through_the_sequencer_with_multisine():
    spec = load_tests("paper-table3")[9]  # y 100 Hz 70 mg
    plc, loop = make_loop()
    out = run_spec(plc, loop, spec, method="multisine")
    assert out.state == "DONE" and out.frf.method == "multisine"
    assert out.errors().max() < 0.5 and out.offaxis().max() < 0.5


def test_the_controller_holds_the_loaded_test_and_its_events_log():
    """GetStatus gives the loaded spec as the controller holds it (any UI, any reload);
    GetLog gives its events ring, with notes (a station taking control) in it."""
    plc, loop = make_loop()
    assert plc.command(m.GetStatus(), loop.k).data["spec_json"] == ""
    assert plc.command(m.LoadTest(spec_json=SPEC.model_dump_json()), loop.k).ok
    held = plc.command(m.GetStatus(), loop.k).data["spec_json"]
    assert parse_spec(held) == SPEC
    assert plc.command(m.Note(kind="control_taken", message="station ab took"),
                       loop.k).ok
    log = plc.command(m.GetLog(), loop.k).data
    kinds = [(e["source"], e["kind"]) for e in log["events"]]
    assert ("controller", "test_loaded") in kinds and kinds[-1] == ("operator",
                                                                    "control_taken")
    seqs = [e["seq"] for e in log["events"]]
    assert seqs == sorted(seqs) and log["last_seq"] == seqs[-1]
    newer = plc.command(m.GetLog(since=seqs[-2]), loop.k).data["events"]
    assert [e["kind"] for e in newer] == ["control_taken"]


def test_the_events_ring_is_bounded():
    plc = Plc(PlcSettings(event_log_size=10), 250)
    for i in range(25):
        plc.command(m.Note(kind="n", message=str(i)), 0)
    events = plc.command(m.GetLog(), 0).data["events"]
    assert [e["message"] for e in events] == [str(i) for i in range(15, 25)]


def test_timed_run_uids_are_unique_and_sort_by_start():
    from microvib.controller.shell.service import timed_run_uid

    a = timed_run_uid("table5", 1_797_477_612_345_000_000, 0x3FA9)
    assert a == "20261217T032012345Z-3fa9-table5"
    b = timed_run_uid("table5", 1_797_477_612_346_000_000, 0x0001)
    assert a != b and sorted([b, a]) == [a, b]
    assert timed_run_uid("t", 1_797_477_612_345_000_000, 1) != \
        timed_run_uid("t", 1_797_477_612_345_000_000, 2)
def test_events_with_numpy_values_encode() -> None:
    """A light payload's test extended its settle with numpy floats in the event data, and
    the controller died encoding it (paper-table3 on rigs/light-payload.toml)."""
    from microvib.proto.codec import encode

    plc = Plc(PlcSettings(), 250)
    plc.take_outbox()
    plc._event(0, "settle_extended", "settle extended", settle_s=np.float64(2.5),
               n=np.int64(3))
    (ev,) = plc.take_outbox()
    assert ev.data == {"settle_s": 2.5, "n": 3} and type(ev.data["n"]) is int
    assert encode(ev)


def test_io_goes_op_only_on_fresh_feedback():
    """Feedback that is valid but a backlog behind the task (a DAQ that came up after the
    task started) does not bring the I/O to OP: a motion started on it would trip the
    watchdog at the first hiccup. OP comes once the feedback is within a quarter of the
    watchdog (125 ticks at 100 ms), and the watchdog itself still allows 500."""
    b = 5
    plc = Plc(PlcSettings(credit_window_blocks=4), b)
    plc.configure(plant_info())
    out = np.zeros((b, 6))
    k = 0
    for _ in range(60):  # the task runs 300 ticks ahead of any feedback
        plc.drive(k, out)
        k += b
    assert plc.io.value == "SAFEOP"
    fb = 0
    while k - (fb + b) > 125:  # the backlog comes in, one old block per new one
        plc.feedback(fb, np.zeros((b, 6)), True)
        fb += b
        assert plc.io.value == "SAFEOP", f"OP on feedback {k - fb} ticks old"
        plc.feedback(fb, np.zeros((b, 6)), True)
        fb += b
        plc.drive(k, out)
        k += b
    plc.feedback(fb, np.zeros((b, 6)), True)
    assert plc.io.value == "OP" and k - (fb + b) <= 125


def _op_at_rest(b: int, w: int) -> tuple[Plc, np.ndarray, int]:
    plc = Plc(PlcSettings(credit_window_blocks=w), b)
    plc.configure(plant_info())
    out = np.zeros((b, 6))
    k = 0
    for _ in range(4):
        plc.drive(k, out)
        plc.feedback(k, np.zeros((b, 6)), True)
        k += b
    assert plc.io.value == "OP"
    plc.take_outbox()
    return plc, out, k


def test_outputs_wait_for_fresh_feedback_when_blocks_were_lost_at_rest():
    """Fast pacing, B = 50, W = 8 (the chaos suite's lab): a link cut lost four feedback
    blocks (200 ticks) just before the task stood idle. A motion started on that lags
    200 + 400 ticks (its credit window) and trips the 500-tick watchdog before its first
    feedback: so at rest the outputs go SAFEOP and come back OP on fresh feedback."""
    b, w = 50, 8
    plc, out, k = _op_at_rest(b, w)
    for _ in range(4):  # made, but their feedback never comes
        plc.drive(k, out)
        k += b
    plc.rest_check(k)
    assert plc.io.value == "SAFEOP"
    (ev,) = plc.take_outbox()
    assert "at rest" in ev.message and "waiting for fresh feedback" in ev.message
    r = plc.command(m.Jog(leg=1, amplitude_n=1.0, freq_hz=7.0, duration_s=0.5), k)
    assert not r.ok and "SAFEOP" in r.error
    plc.drive(k, out)
    plc.feedback(k, np.zeros((b, 6)), True)
    assert plc.io.value == "OP"


def test_rest_check_keeps_op_within_the_slack_and_during_motion():
    """100 ticks of lag are still fit (watchdog 500 less the window's 400); a lag during
    a motion is the watchdog's business, not the rest check's."""
    b, w = 50, 8
    plc, out, k = _op_at_rest(b, w)
    for _ in range(2):
        plc.drive(k, out)
        k += b
    plc.rest_check(k)
    assert plc.io.value == "OP" and not plc.take_outbox()
    assert plc.command(m.Jog(leg=1, amplitude_n=1.0, freq_hz=7.0, duration_s=5.0), k).ok
    for _ in range(3):
        plc.drive(k, out)
        k += b
    plc.rest_check(k)
    assert plc.io.value == "OP"


def test_a_held_io_stays_safeop_on_fresh_feedback_until_released():
    """The shell holds the outputs (a peer lost or just back): SAFEOP at rest with the
    reason, no OP on valid feedback while held, OP on the next valid block once released."""
    b, w = 50, 8
    plc, out, k = _op_at_rest(b, w)
    plc.rest_check(k, "waiting for plant")
    assert plc.io.value == "SAFEOP"
    (ev,) = plc.take_outbox()
    assert ev.message.endswith("at rest: waiting for plant")
    plc.drive(k, out)
    plc.feedback(k, np.zeros((b, 6)), True)
    k += b
    assert plc.io.value == "SAFEOP"
    plc.rest_check(k)
    plc.drive(k, out)
    plc.feedback(k, np.zeros((b, 6)), True)
    assert plc.io.value == "OP"
