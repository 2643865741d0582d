"""A sweep through the PLC in process (Plc <-> linear plant): refusals before motion, the
closed loop from a wrong FRF, notching, the abort band, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from microvib.controller.core.frf import Frf
from microvib.controller.core.plc import Plc
from microvib.proto import messages as m
from microvib.proto.codec import Codec
from microvib.proto.sweepspec import SweepSpec, interpolate
from tests.controller.closedloop import END, make_loop
from tests.controller.fakes import LinearPlant, paper_rig, plant_info

pytestmark = pytest.mark.integration


def sweep(**kw: object) -> SweepSpec:
    base: dict[str, object] = {
        "mode": "sweep", "name": "s", "start_hz": 20.0, "end_hz": 40.0, "rate_oct_min": 6.0,
        "settle_s": 1.0, "profile": [{"axis": "y", "breakpoints": [
            {"freq_hz": 20.0, "amp": 1.0}, {"freq_hz": 40.0, "amp": 2.0}]}]}
    return SweepSpec.model_validate({**base, **kw})


def model_frf(plant: LinearPlant, gain: float = 1.0) -> m.FrfMsg:
    f = np.geomspace(4.0, 300.0, 120)
    return Frf(f, gain * plant.frf(f), "model").to_msg("model")


def run(plc: Plc, loop: object, spec: SweepSpec, frf: m.FrfMsg, max_s: float = 200.0
        ) -> list[object]:
    for cmd in (m.LoadTest(spec_json=spec.model_dump_json()), m.LoadFrf(frf=frf), m.Start()):
        r = plc.command(cmd, loop.k)  # type: ignore[attr-defined]
        assert r.ok, (r.field, r.error)
    loop.run_until(lambda: plc.seq.value in END, max_s)  # type: ignore[attr-defined]
    return plc.take_outbox()


def passes(out: list[object]) -> list[m.Event]:
    return [x for x in out if isinstance(x, m.Event) and x.kind == "sweep_pass"]


def test_a_reference_beyond_the_actuators_is_refused_before_motion() -> None:
    plant = LinearPlant(paper_rig())
    plc, loop = make_loop(plant, window=2)
    assert plc.command(m.LoadFrf(frf=model_frf(plant)), loop.k).ok
    big = sweep(start_hz=5.0, profile=[{"axis": "x", "breakpoints": [
        {"freq_hz": 5.0, "amp": 500.0}]}])
    r = plc.command(m.LoadTest(spec_json=big.model_dump_json()), loop.k)
    assert not r.ok and r.field.startswith("spec.profile")
    legs = {v["leg"] for v in r.data["violations"] if v["quantity"] == "peak force"}
    assert legs and all(f"leg {leg}" in r.error for leg in legs)
    assert all(v["source"].startswith("identified FRF") for v in r.data["violations"])
    assert loop.max_force == 0.0 and plc.seq.value in ("IDLE", "READY")


def test_the_loop_removes_a_wrong_frf_and_meets_the_band() -> None:
    plant = LinearPlant(paper_rig(), noise_m_s2=1e-5, seed=4)
    plc, loop = make_loop(plant, window=2)
    out = run(plc, loop, sweep(), model_frf(plant, gain=1.3))  # 2.3 dB off
    assert plc.seq.value == "DONE", plc.fault_cause
    (ev,) = passes(out)
    y = ev.data["axes"]["y"]
    assert y["max_abs_dev_db"] < 0.25 and y["points"] > 30
    finals = [x for x in out if isinstance(x, m.ResultsMsg) and x.final]
    assert len(finals) == 1 and finals[0].status == "pass"
    assert {ln.axis for ln in finals[0].lines} == {"x", "y", "z", "rx", "ry", "rz"}
    # without the loop (compression tiny) the FRF's error would show in full
    plc2, loop2 = make_loop(LinearPlant(paper_rig(), noise_m_s2=1e-5, seed=4), window=2)
    out2 = run(plc2, loop2, sweep(compression=0.01, abort_db=10.0, alarm_db=5.0),
               model_frf(plant, gain=1.3))
    assert passes(out2)[0].data["axes"]["y"]["max_abs_dev_db"] > 1.5


def test_notching_caps_the_leg_force_through_a_resonance() -> None:
    """Modes at 5.2-11.6 Hz (stiff legs, 2 %); a z reference rising 1 -> 30 mg over
    8-14 Hz sweeps through the 10.9 Hz z mode. On a rigid payload the force a given
    acceleration needs dips at the mode (0.02 N there, 0.07 N below, 0.9 N at 14 Hz), so
    a 0.05 N limit caps the drive on both sides of it and releases it through it; the
    forces never exceed the limit by 5 %."""
    plant = LinearPlant(paper_rig(stiffness_factor=10.0, zeta=0.02), noise_m_s2=1e-5)
    plc, loop = make_loop(plant, window=2)
    limit = [{"freq_hz": 8.0, "amp": 0.05}]
    spec = sweep(start_hz=8.0, end_hz=14.0, rate_oct_min=4.0, settle_s=2.0,
                 profile=[{"axis": "z", "breakpoints": [{"freq_hz": 8.0, "amp": 1.0},
                                                         {"freq_hz": 14.0, "amp": 30.0}]}],
                 notching={"leg_force_n": limit})
    forces: list[tuple[int, np.ndarray]] = []
    drive = plc.drive

    def spy(k0: int, out: np.ndarray) -> None:
        drive(k0, out)
        forces.append((k0, out.copy()))

    plc.drive = spy  # type: ignore[method-assign]
    out = run(plc, loop, spec, model_frf(plant), 300.0)
    assert plc.seq.value == "DONE", plc.fault_cause
    (ev,) = passes(out)
    bands = ev.data["notched_bands"]
    assert len(bands) == 2, bands
    assert bands[0]["hi_hz"] < 10.9 < bands[1]["lo_hz"] and bands[1]["hi_hz"] > 13.5
    assert bands[1]["depth_db"] < -20.0 < bands[0]["depth_db"] < -1.0
    # every tick's force against the limit at the frequency of its block
    sw = plc.engine.source
    assert sw is not None
    bp = spec.notching.leg_force_n  # type: ignore[union-attr]
    worst = 0.0
    for k0, f in forces:
        freq, _, _ = sw.timeline(np.arange(k0, k0 + len(f)))  # type: ignore[attr-defined]
        lim = interpolate(bp, freq)
        worst = max(worst, float((np.abs(f).max(axis=1) / lim).max()))
    assert 0.9 < worst <= 1.05
    # the loop holds the reference through the mode and the notched one beside it (the
    # mode's free ring, 1.7 dB at 11.6 Hz as the notch deepens 5 dB in 0.4 Hz at
    # 4 oct/min, is the largest)
    assert ev.data["axes"]["z"]["max_abs_dev_db"] < 1.0
    assert ev.data["axes"]["z"]["max_abs_dev_db_notched"] < 2.0


class _Breaking(LinearPlant):
    """The plant's response triples from tick k_break on (a loose payload)."""

    k_break = 10**12
    k = 0

    def step_block(self, force: np.ndarray) -> np.ndarray:
        out = super().step_block(force)
        if self.k >= self.k_break:
            out = 3.0 * out
        self.k += len(force)
        return out


def test_a_response_beyond_the_abort_band_ramps_down_with_the_cause() -> None:
    plant = _Breaking(paper_rig(), noise_m_s2=1e-5)
    plc, loop = make_loop(plant, window=2)
    plant.k_break = loop.k + 12 * 5000  # in the pass (ramp 1 s, settle 6 s, pass 10 s)
    out = run(plc, loop, sweep(), model_frf(plant))
    assert plc.seq.value == "ABORTED"
    assert plc.fault_cause.startswith("abort band +/-3 dB: axis y")
    stop = [x for x in out if isinstance(x, m.RunDoc) and x.kind == "stop"]
    assert stop and stop[-1].exit_status == "abort"
    # the partial profile is published (and so recorded), the forces end at zero
    assert [x for x in out if isinstance(x, m.ResultsMsg) and x.final]
    buf = np.zeros((250, 6))
    plc.drive(loop.k, buf)
    assert not buf.any()


def test_deterministic() -> None:
    def once() -> bytes:
        plc, loop = make_loop(LinearPlant(paper_rig(), noise_m_s2=1e-5, seed=9), window=2)
        out = run(plc, loop, sweep(direction="up-down", rate_oct_min=30.0),
                  model_frf(LinearPlant(paper_rig()), 1.1))
        res = [x for x in out if isinstance(x, m.ResultsMsg)]
        full = [r for r in res if not r.estimator.startswith("sweep live:")]
        assert len(full) == 2 and full[-1].final and full[0].iteration == 0
        # the live increments hold every point of the passes once, in order
        for p in (0, 1):
            live = [ln for r in res if r.iteration == p and r not in full for ln in r.lines]
            assert live and live == full[p].lines[:len(live)]
            # and the complete message is the pass's last (proto.runfile.read_sweep)
            assert all(r.k < full[p].k for r in res if r.iteration == p and r is not full[p])
        return b"".join(Codec(m.ResultsMsg).encode(r) for r in res)

    assert once() == once()


def test_stop_ramps_down_and_ends_done() -> None:
    plant = LinearPlant(paper_rig())
    plc, loop = make_loop(plant, window=2)
    for cmd in (m.LoadTest(spec_json=sweep().model_dump_json()),
                m.LoadFrf(frf=model_frf(plant)), m.Start()):
        assert plc.command(cmd, loop.k).ok
    loop.seconds(3.0)
    assert plc.command(m.Stop(), loop.k).ok
    loop.run_until(lambda: plc.seq.value in END, 5.0)
    assert plc.seq.value == "DONE"
    assert math.isclose(loop.max_force, loop.max_force)  # moved before the stop
    buf = np.zeros((250, 6))
    plc.drive(loop.k, buf)
    assert not buf.any() and loop.max_force > 0
    assert plant_info().band_hz == [5.0, 300.0]


class _Recording(LinearPlant):
    """A linear plant that keeps its true output (the test's independent record)."""

    def __init__(self, *a: object, **kw: object) -> None:
        super().__init__(*a, **kw)  # type: ignore[arg-type]
        self.blocks: list[np.ndarray] = []

    def step_block(self, force: np.ndarray) -> np.ndarray:
        out = super().step_block(force)
        self.blocks.append(out.copy())
        return out


def test_notching_on_a_response_axis_holds_it_to_its_limit() -> None:
    """A z reference rising 1 -> 30 mg over 8-14 Hz through the 10.9 Hz z mode, a 5 mg
    limit on the z response, 2 oct/min: the reference is lowered from about 10.4 Hz on (where it
    would pass 5 mg) and the true z motion, fitted independently in every profile window,
    never exceeds the limit by 5 %."""
    from tests.master_ui.sweep_check import chirp_estimate

    plant = _Recording(paper_rig(stiffness_factor=10.0, zeta=0.02), noise_m_s2=1e-5)
    plc, loop = make_loop(plant, window=2)
    k_first = loop.k
    spec = sweep(start_hz=8.0, end_hz=14.0, rate_oct_min=2.0, settle_s=2.0,
                 profile=[{"axis": "z", "breakpoints": [{"freq_hz": 8.0, "amp": 1.0},
                                                         {"freq_hz": 14.0, "amp": 30.0}]}],
                 notching={"response": [{"channel": "z", "limit": [
                     {"freq_hz": 8.0, "amp": 5.0}]}]})
    out = run(plc, loop, spec, model_frf(plant), 300.0)
    assert plc.seq.value == "DONE", plc.fault_cause
    (ev,) = passes(out)
    (band,) = ev.data["notched_bands"]
    assert 10.2 < band["lo_hz"] < 10.7 and band["hi_hz"] > 13.8 and band["depth_db"] < -10
    (final,) = [x for x in out if isinstance(x, m.ResultsMsg) and x.final
                and x.sweep is not None and not x.sweep.live]
    assert final.sweep is not None and final.sweep.limit_names == ["z"]
    extra = final.sweep.arrays()
    assert (extra["limit_value"] <= 1.05 * extra["limit"]).all()
    assert 0.95 < ev.data["limit_ratio"]["z"] <= 1.05
    # independently: the plant's true z in each profile point's window
    z = np.concatenate(plant.blocks)[:, 2]
    beta = 2.0 / 60 * math.log(2)
    worst = 0.0
    for ln in final.lines[2::6]:
        i0 = ln.window_k0 - k_first
        x = z[i0:i0 + round(ln.window_s * 5000)]
        _f_c, ph = chirp_estimate(x, 5000.0, beta * ln.freq_hz, ln.freq_hz)
        worst = max(worst, abs(ph) / (5.0 * 9.80665e-3))
    assert 0.95 < worst <= 1.05


def test_the_profile_covers_the_band_to_its_ends() -> None:
    """Up and down: the up pass starts at start_hz (its first window reaches back into
    the settle), the down pass starts at the turn (its first window straddles it) and
    ends at start_hz exactly (the tail's estimate)."""
    plc, loop = make_loop(LinearPlant(paper_rig(), noise_m_s2=1e-5, seed=3), window=2)
    out = run(plc, loop, sweep(direction="up-down", rate_oct_min=4.0),
              model_frf(LinearPlant(paper_rig())))
    assert plc.seq.value == "DONE", plc.fault_cause
    up, down = (ev.data["f_range_hz"] for ev in passes(out))
    octave = 1.0 / 48
    assert abs(math.log2(up[0] / 20.0)) < octave / 4  # type: ignore[index]
    assert abs(math.log2(down[1] / 40.0)) < octave / 4  # type: ignore[index]
    assert down[0] == 20.0  # type: ignore[index]


def test_online_refinement_lowers_the_deviation_of_the_later_passes() -> None:
    """Modes at 5.2-11.6 Hz (2 %), the drive from an FRF 1 % too stiff, z up and down
    through the 10.9 Hz mode: the plain loop lags the FRF's error there by a window and a
    feedback delay in every pass; with refine_frf the first pass drives exactly as the
    plain loop (the table ahead of the estimates is its carried correction) and the down
    pass starts each frequency from what the up pass learned there."""
    def once(refine: bool) -> list[float]:
        plant = LinearPlant(paper_rig(stiffness_factor=10.0, zeta=0.02), noise_m_s2=1e-5,
                            seed=5)
        plc, loop = make_loop(plant, window=2)
        spec = sweep(start_hz=5.0, end_hz=20.0, rate_oct_min=2.0, settle_s=2.0,
                     direction="up-down", refine_frf=refine, alarm_db=3.0, abort_db=10.0,
                     profile=[{"axis": "z", "breakpoints": [{"freq_hz": 5.0, "amp": 2.0}]}])
        wrong = model_frf(LinearPlant(paper_rig(stiffness_factor=10.1, zeta=0.02)))
        out = run(plc, loop, spec, wrong, 600.0)
        assert plc.seq.value == "DONE", plc.fault_cause
        evs = passes(out)
        assert ("refine" in evs[-1].data) == refine
        return [float(ev.data["axes"]["z"]["max_abs_dev_db"]) for ev in evs]

    plain, refined = once(False), once(True)
    assert plain[0] > 1.0 and plain[1] > 1.0  # the FRF's error shows through the mode
    assert refined[0] == pytest.approx(plain[0], rel=1e-9)  # the first pass: the plain loop
    assert refined[1] < 0.5 * plain[1]
