"""FRF identification against a known linear plant: stepped (the paper) and multisine."""

import numpy as np
import pytest

import microvib.controller.core.commands as commands
from microvib.controller.core.engine import Segment, Wait
from microvib.proto import messages as m
from microvib.proto.testspec import IdentSpec
from tests.controller.closedloop import identify, make_loop
from tests.controller.fakes import LinearPlant, paper_rig


def col_err_pct(h, ref):
    """Per element |H - H_ref| in % of the reference column's norm, (n, 6, 6)."""
    return 100 * np.abs(h - ref) / np.linalg.norm(ref, axis=1)[:, None, :]


def plan_seconds(plan, fs=5000):
    """Dry-run an open-loop plan: its emulated time from start to the last window end."""
    from microvib.controller.core.engine import Measurement
    k, handles, answer, end = 0, [], None, 0
    try:
        while True:
            instr = plan.send(answer)
            if isinstance(instr, Wait):
                for h in instr.handles:
                    h.done = True
                    h.phasors = np.full((len(h.freqs_hz), 6), 0.5, complex)
                answer = instr.handles
                continue
            assert isinstance(instr, Segment)
            answer = [Measurement(k + w.offset, k + w.offset + w.ticks, w.freqs_hz, w.tag)
                      for w in instr.windows]
            end = max([end] + [h.kb for h in answer])
            handles += answer
            k += instr.hold
    except StopIteration:
        return end / fs


@pytest.fixture(scope="module")
def multisine():
    plant = LinearPlant(paper_rig())
    plc, loop = make_loop(plant)
    frf = identify(plc, loop, "multisine")
    return plc, plant, frf


def test_multisine_meets_half_a_percent_over_the_band(multisine):
    plc, plant, frf = multisine
    assert len(frf.freqs_hz) >= 60 and frf.freqs_hz[0] == 5.0 and frf.freqs_hz[-1] == 300.0
    err = col_err_pct(frf.h, plant.frf(frf.freqs_hz))
    assert err.max() <= 0.5, err.max()
    np.testing.assert_allclose(frf.cond, np.linalg.cond(plant.frf(frf.freqs_hz)), rtol=1e-2)
    assert frf.coherence is not None and frf.coherence.min() > 0.99
    msgs = [x for x in plc.take_outbox() if isinstance(x, m.FrfMsg)]
    assert msgs and msgs[-1].method == "multisine" and len(msgs[-1].coherence) > 0


def test_multisine_forces_stay_within_the_level(multisine):
    _plc, _, _frf = multisine
    # level 0.25 of 45 N: the loop recorded the largest force it sent
    # (checked on a fresh loop to keep the fixture's history clean)
    plc2, loop2 = make_loop()
    identify(plc2, loop2, "multisine")
    assert loop2.max_force <= 0.25 * 45.0 + 1e-9
    assert loop2.max_force >= 0.2 * 45.0


def test_stepped_is_the_papers_method_and_ten_times_slower(multisine, monkeypatch):
    """The same accuracy costs the stepped method >10x the emulated time: its error at
    the hard low lines with 2 s settle is still no better than multisine's, and its
    plan over the same 64 lines takes > 10x longer."""
    _plc_ms, plant, frf_ms = multisine
    monkeypatch.setattr(commands, "IdentSpec", lambda: IdentSpec(settle_s=2.0, periods=10))
    plc, loop = make_loop(plant=LinearPlant(paper_rig()))
    low = np.array([5.0, 6.0, 7.0, 8.0])
    cfg = plc._ident_config("stepped")
    cfg_low = type(cfg)(**{**cfg.__dict__, "freqs_hz": low})
    from microvib.controller.core.ident import stepped_plan
    plc.engine.start(stepped_plan(cfg_low), loop.k)
    plc.run = None
    loop.run_until(lambda: plc.engine.finished or plc.engine.result is not None, 400)
    frf_st = plc.engine.result
    err_st = col_err_pct(frf_st.h, plant.frf(low)).max()
    sel = np.isin(frf_ms.freqs_hz, low)
    err_ms = col_err_pct(frf_ms.h[sel], plant.frf(low)).max()
    assert err_st >= err_ms
    full = plan_seconds(stepped_plan(cfg))
    assert len(cfg.freqs_hz) == 64
    assert frf_ms.emulated_s * 10 <= full, (frf_ms.emulated_s, full)
    print(f"stepped 2 s settle: low-line err {err_st:.3f} %, full-band plan {full:.0f} s; "
          f"multisine err {err_ms:.3f} % in {frf_ms.emulated_s:.1f} s")


def test_stepped_identification_at_test_lines():
    plant = LinearPlant(paper_rig())
    plc, loop = make_loop(plant)
    from microvib.proto.testspec import parse_spec
    spec = parse_spec({"name": "s", "lines": [{"freq_hz": 20.0, "x_mg": 1}, {"freq_hz": 150.0,
                       "y_mg": 1}], "identification": {"settle_s": 1.0, "periods": 20}})
    assert plc.command(m.LoadTest(spec_json=spec.model_dump_json()), loop.k).ok
    frf = identify(plc, loop, "stepped")
    assert frf.method == "stepped" and frf.freqs_hz.tolist() == [20.0, 150.0]
    assert col_err_pct(frf.h, plant.frf(frf.freqs_hz)).max() < 0.2
    assert plc.seq.value == "READY"
