"""Plant identity (issue 15): an FRF belongs to one plant session; a changed or restarted
plant invalidates it, Start then refuses "plant changed since identification", and the
identification range follows the plant's band_hz (nothing goes to IDLE silently)."""

from __future__ import annotations

import msgspec
import numpy as np

from microvib.controller.core.plc import Plc
from microvib.controller.core.settings import PlcSettings
from microvib.controller.core.states import Seq
from microvib.proto import messages as m
from microvib.proto.testspec import parse_spec
from tests.controller.closedloop import END, make_loop, model_frf_msg, run_spec
from tests.controller.fakes import LinearPlant, paper_rig, plant_info

NOMINAL = LinearPlant(paper_rig())
SPEC = parse_spec({"name": "id", "lines": [{"freq_hz": 50.0, "x_mg": 10.0}], "ramp_s": 0.2,
                   "settle_s": 0.3, "dwell_s": 1.0})


def _ready() -> tuple[Plc, object]:
    plc, loop = make_loop()
    assert plc.command(m.LoadFrf(frf=model_frf_msg(NOMINAL, SPEC.freqs_hz())),
                       loop.k).ok
    assert plc.command(m.LoadTest(spec_json=SPEC.model_dump_json()), loop.k).ok
    assert plc.seq.value == "READY"
    return plc, loop


def test_the_frf_carries_the_plant_identity() -> None:
    plc, _ = _ready()
    assert plc.plant_id and plc.frf is not None and plc.frf.plant_id == plc.plant_id
    assert plc.frf.to_msg("u").plant_id == plc.plant_id


def test_a_restarted_plant_invalidates_the_frf_and_start_refuses() -> None:
    plc, loop = _ready()
    before = plc.plant_id
    plc.take_outbox()
    plc.configure(plant_info())  # the same description, a new session (the token came back)
    assert plc.plant_id != before and plc.frf is None and plc.seq.value == "IDLE"
    ev = [e for e in plc.take_outbox() if isinstance(e, m.Event) and e.kind == "frf_invalidated"]
    assert ev and "plant changed since identification" in ev[0].message
    loop.step(6)
    r = plc.command(m.Start(), loop.k)
    assert not r.ok and "plant changed since identification" in r.error and r.field == "frf"
    # an FRF stamped with the old plant is refused; identifying (or a model FRF) again works
    old = msgspec.structs.replace(model_frf_msg(NOMINAL, SPEC.freqs_hz()), plant_id=before)
    r = plc.command(m.LoadFrf(frf=old), loop.k)
    assert not r.ok and r.field == "frf.plant_id"
    assert plc.command(m.LoadFrf(frf=model_frf_msg(NOMINAL, SPEC.freqs_hz())),
                       loop.k).ok
    assert plc.seq.value == "READY" and plc.command(m.Start(), loop.k).ok


def test_a_plant_swap_during_a_run_faults_with_that_cause() -> None:
    plc, loop = _ready()
    assert plc.command(m.Start(), loop.k).ok
    loop.step(10)
    other = plant_info(peak_force_n=60.0)  # another plant answers plant/info
    plc.configure(other)
    assert loop.run_until(lambda: plc.seq.value in END, 30)
    assert plc.seq.value == "FAULT"
    assert "plant changed since identification" in plc.fault_cause


def test_identification_follows_the_plant_band() -> None:
    info = plant_info()
    wide = msgspec.structs.replace(info, band_hz=[2.0, 400.0])
    plc = Plc(PlcSettings(), 250)
    plc.configure(wide)
    spec = parse_spec({"name": "edges", "lines": [{"freq_hz": 3.0, "x_mg": 5.0},
                                                  {"freq_hz": 350.0, "x_mg": 5.0}]})
    for method in ("multisine", "stepped"):
        freqs = plc._ident_config(method, spec).freqs_hz
        assert np.any(np.isclose(freqs, 3.0)) and np.any(np.isclose(freqs, 350.0)), method
    grid = plc._ident_config("multisine").freqs_hz
    assert grid.min() < 5.0 and grid.max() > 300.0  # the band, not a fixed 5-300 Hz


def test_an_identification_that_leaves_the_test_uncovered_says_why() -> None:
    plc, loop = make_loop()
    plc.spec, plc.frf = SPEC, None  # an identification that gave no usable FRF
    plc.run = plc._begin_run("identification", "id", SPEC.freqs_hz(), loop.k, {})
    plc.seq, plc.pending = Seq.IDENTIFYING, (Seq.DONE, "success", "")
    plc.take_outbox()
    plc._finish_run(loop.k)
    out = plc.take_outbox()
    assert plc.seq.value == "IDLE"
    moved = [e for e in out if isinstance(e, m.Event) and e.kind == "sequencer_state"]
    assert "not READY: the FRF does not cover the test's lines at 50 Hz" in moved[-1].message
    assert any(isinstance(e, m.Event) and e.kind == "not_ready" for e in out)


def test_lines_at_the_band_edges_are_identified_and_driven_or_refused_at_load() -> None:
    """On a plant declaring 6-400 Hz: lines at 6 and 400 Hz exactly are identified
    (multisine: its range follows the band, not a fixed 5-300 Hz) and driven within 1 %;
    one just outside is refused at Load, naming it. (The band starts above the paper rig's
    1.6-4.2 Hz modes: a line between lightly damped modes needs a settle of 7 decay times,
    DRIVER_GUIDE.md, which a plant without a declared model cannot get by itself.)"""
    plc, loop = make_loop()
    plc.configure(msgspec.structs.replace(plant_info(), band_hz=[6.0, 400.0]))
    loop.step(6)
    for f_hz in (5.9, 400.5):
        outside = parse_spec({"name": "out", "lines": [{"freq_hz": f_hz, "x_mg": 1.0}]})
        r = plc.command(m.LoadTest(spec_json=outside.model_dump_json()), loop.k)
        assert not r.ok and r.field == "spec.lines.0.freq_hz" and \
            "outside the rig's band [6.0, 400.0]" in r.error, (r.field, r.error)
    edges = parse_spec({"name": "edges", "lines": [{"freq_hz": 6.0, "x_mg": 5.0},
                                                   {"freq_hz": 400.0, "z_mg": 10.0}],
                        "ramp_s": 1.0, "settle_s": 4.0, "dwell_s": 2.0})
    out = run_spec(plc, loop, edges, method="multisine")
    assert out.state == "DONE", out.cause
    assert out.errors().size == 2 and out.errors().max() < 1.0, out.errors()
    assert out.frf is not None and out.frf.freqs_hz.min() <= 6.0 \
        and out.frf.freqs_hz.max() >= 400.0
