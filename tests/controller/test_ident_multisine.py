"""Multisine identification on a rig whose suspension modes sit inside the band.

The rig: the paper rig (plant_sim's Rig model) with a 12 kg payload and stiffer legs, modes
5.5-11.7 Hz (the light-payload rig of issue 10), run as plant_sim's nonlinear plant in
process, noise and spread off, so the identified FRF is compared with the plant's true FRF
(plant_sim.core.linear.frf_model, imported by the test only). Test lines off the 1 Hz grid
(5.5, 7.4535, 10.2 Hz) must be measured at their own frequency, lines at and next to the
modes within 1 %, and the probe must keep every leg inside its stroke and speed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from microvib.bench_ident import SimLoop, col_err_pct
from microvib.controller.core.frf import Frf
from microvib.controller.core.ident import (
    leg_disp_per_n,
    mode_lines,
    multisine_lines,
    multisine_unit,
    scale_to_limits,
    water_fill_cap,
)
from microvib.controller.core.premotion import rig_model, rig_modes
from microvib.plant_sim.core.linear import frf_model
from microvib.plant_sim.core.rig import Rig
from microvib.plant_sim.rig_file import load_rig
from microvib.proto import messages as m

TEST_LINES = (5.5, 7.4535, 10.2, 33.0)
SPEC = {"name": "light-offgrid", "identification": {"method": "multisine", "level": 0.2},
        "lines": [{"freq_hz": 5.5, "x_mg": 1.0}, {"freq_hz": 7.4535, "y_mg": 1.0},
                  {"freq_hz": 10.2, "rx_mrad_s2": 5.0}, {"freq_hz": 33.0, "z_mg": 5.0}]}


def light_rig() -> Rig:
    """The paper rig with a 12 kg payload (COM 20 mm above O), 15 kN/m legs and 1.5 kN/m
    unloading springs: modes 5.5, 5.5, 7.6, 10.2, 10.2, 11.7 Hz, inside the 5-300 Hz band."""
    paper = load_rig(None)
    body = paper.body.model_copy(update={
        "mass_kg": 12.0, "com_m": (0.0, 0.0, 0.020),
        "inertia_com_kg_m2": ((0.10, 0.0, 0.0), (0.0, 0.10, 0.0), (0.0, 0.0, 0.15))})
    legs = paper.legs.model_copy(update={"stiffness_n_m": 15000.0})
    unloading = paper.unloading.model_copy(update={"stiffness_n_m": 1500.0,
                                                   "attach_z_m": 0.020})
    return paper.model_copy(update={"name": "light", "body": body, "legs": legs,
                                    "unloading": unloading}).ideal()


class LegRecorder:
    """Steps a SimLoop block by block and keeps the largest leg displacement (m) and speed
    (m/s) seen at the block ends (J q and J qd of the plant's state)."""

    def __init__(self, loop: SimLoop) -> None:
        self.loop, self.stroke_m, self.speed_m_s = loop, 0.0, 0.0
        self.jac = loop.info.jacobian_array()
        self._step = loop.step
        loop.step = self.step  # type: ignore[method-assign]

    def step(self, n_blocks: int = 1) -> None:
        for _ in range(n_blocks):
            self._step(1)
            x = self.loop.plant.state
            self.stroke_m = max(self.stroke_m, float(np.abs(self.jac @ x[:6]).max()))
            self.speed_m_s = max(self.speed_m_s, float(np.abs(self.jac @ x[6:12]).max()))


@pytest.fixture(scope="module")
def identified():
    rig = light_rig()
    loop = SimLoop(rig, block=50)  # 10 ms blocks: the recorder samples the legs finely
    rec = LegRecorder(loop)
    r = loop.command(m.LoadTest(spec_json=json.dumps(SPEC)))
    assert r.ok, r.error
    r = loop.command(m.Identify(method="multisine"))
    assert r.ok, r.error
    assert loop.run_until(lambda: loop.plc.seq.value != "IDENTIFYING", 600)
    assert loop.plc.frf is not None, loop.plc.fault_cause
    return rig, loop, rec, loop.plc.frf


def test_the_rig_has_its_modes_in_band():
    info = SimLoop(light_rig()).info
    freqs = [x.freq_hz for x in info.modes]
    assert min(freqs) > 5.0 and max(freqs) < 12.0
    assert info.model_m and info.model_c and info.model_k


def test_every_test_line_is_a_multisine_line_and_measured(identified):
    _rig, loop, _rec, frf = identified
    for f in TEST_LINES:
        assert np.min(np.abs(frf.freqs_hz - f)) < 1e-9, f
    notes = loop.plc._frf_fill(np.array(TEST_LINES))
    assert [n["note"] for n in notes] == ["measured"] * len(TEST_LINES)
    r = loop.command(m.CheckTest(spec_json=json.dumps(SPEC)))
    assert r.ok and [n["method"] for n in r.data["frf_fill"]] == ["measured"] * 4
    assert r.data["predicted"]["source"].startswith("identified FRF")


def test_lines_at_and_next_to_the_modes_within_one_percent(identified):
    """Within +/-4 zeta f of every mode there are at least three lines, and every line
    there (and every test line) is within 1 % (element error / column norm) of the
    plant's true FRF; measured: <= 0.25 %."""
    rig, loop, _rec, frf = identified
    err = col_err_pct(frf.h, frf_model(rig, frf.freqs_hz)).max(axis=(1, 2))
    modes, zetas = rig_modes(loop.info, rig_model(loop.info, loop.plc.jacobian), 0.02)
    worst = 0.0
    for f_m, z in zip(modes, zetas, strict=True):
        near = np.abs(frf.freqs_hz - f_m) <= 4 * z * f_m
        assert near.sum() >= 3, (f_m, frf.freqs_hz[near])
        assert err[near].max() <= 1.0, (f_m, err[near])
        worst = max(worst, float(err[near].max()))
    tests = np.isin(np.round(frf.freqs_hz, 6), np.round(TEST_LINES, 6))
    assert err[tests].max() <= 1.0, err[tests]
    print(f"\nmultisine on in-band modes: {len(frf.freqs_hz)} lines, max err near modes "
          f"{worst:.3f} %, test lines {np.round(err[tests], 3)} %, "
          f"{frf.emulated_s:.0f} s emulated")


def test_the_probe_keeps_every_leg_inside_its_limits(identified):
    """The recorded legs stay within half the stroke and speed, no end stop, no force
    saturation, and the force within level * peak; at the spec's level without the probe
    the worst-case leg motion the model predicts would be three times the stroke budget
    (ident_stroke_fraction) and beyond the speed limit itself."""
    _rig, loop, rec, frf = identified
    lim = loop.info.limits
    assert loop.endstop_legs == 0 and loop.saturated_legs == 0
    assert rec.stroke_m < 0.5 * lim.stroke_m and rec.speed_m_s < 0.5 * lim.max_speed_m_s
    assert loop.max_force <= 0.2 * lim.peak_force_n + 1e-9
    assert frf.info["max_leg_disp_m"] < loop.plc.settings.ident_stroke_fraction * lim.stroke_m
    amps = np.array(frf.info["amplitude_n"])
    assert amps.min() < 0.1 * amps.max()  # the lines at the modes were turned down
    model = rig_model(loop.info, loop.plc.jacobian)
    unit = multisine_unit(frf.freqs_hz)
    r = leg_disp_per_n(frf.freqs_hz, model.frf(frf.freqs_hz), unit, loop.plc.jacobian)
    w = 2 * np.pi * frf.freqs_hz
    stroke = (amps.max() * r).sum(axis=1).max()  # every line at the uncapped amplitude
    speed = (amps.max() * r * w[None, :, None]).sum(axis=1).max()
    assert stroke > 3 * loop.plc.settings.ident_stroke_fraction * lim.stroke_m
    assert speed > lim.max_speed_m_s
    print(f"\nprobe: recorded leg stroke {rec.stroke_m * 1e3:.3f} mm, speed "
          f"{rec.speed_m_s * 1e3:.2f} mm/s (limits {lim.stroke_m * 1e3:g} mm, "
          f"{lim.max_speed_m_s * 1e3:g} mm/s); unprobed worst case {stroke * 1e3:.2f} mm, "
          f"{speed * 1e3:.0f} mm/s")


def test_start_reply_and_run_metadata_carry_the_fill_note(identified):
    _rig, loop, _rec, _frf = identified
    loop.plc.take_outbox()
    r = loop.command(m.Start())
    assert r.ok, r.error
    assert [n["note"] for n in r.data["frf_fill"]] == ["measured"] * 4
    start = [x for x in loop.plc.take_outbox() if isinstance(x, m.RunDoc) and x.kind == "start"]
    assert start and len(start[-1].metadata["frf_fill"]) == 4
    loop.command(m.Stop())
    loop.run_until(lambda: loop.plc.seq.value == "DONE", 30)


# --- pure parts ------------------------------------------------------------------------


def test_mode_lines_follow_the_rule():
    lines = mode_lines((5.0, 300.0), np.array([7.62, 2.0]), np.array([0.02, 0.02]), 0.25)
    # f (1 + k zeta), k in -4 -2 -1 0 1 2 4, snapped to 0.25 Hz, plus the bracketing lines;
    # the 2 Hz mode is outside the band
    assert lines.tolist() == [7.0, 7.25, 7.5, 7.75, 8.0, 8.25]
    assert np.all(np.abs(lines / 0.25 - np.round(lines / 0.25)) < 1e-9)


def test_test_lines_replace_lines_closer_than_a_bin():
    grid = np.array([5.0, 6.0, 7.0, 8.0])
    extra = np.array([7.25, 7.5])
    out = multisine_lines(grid, np.array([7.4535, 6.0, 400.0]), extra, (5.0, 300.0), 0.25)
    assert out.tolist() == [5.0, 6.0, 7.0, 7.4535, 8.0]


def test_water_fill_turns_down_only_the_largest():
    s = np.array([5.0, 1.0, 1.0, 1.0])
    c = water_fill_cap(s, 5.0)
    assert c == pytest.approx(2.0) and np.minimum(s, c).sum() == pytest.approx(5.0)
    assert water_fill_cap(s, 10.0) == np.inf
    amp = scale_to_limits(np.array([5.0, 10, 20, 40]), np.array([1e-3, 1e-5, 1e-5, 1e-5]),
                          np.ones(4), 1e-3, np.inf)
    assert amp[1:].tolist() == [1.0, 1.0, 1.0] and amp[0] == pytest.approx(0.97)


def test_fill_notes_say_how_each_line_was_obtained():
    f = np.array([5.0, 6.0, 7.0, 8.0])
    h = np.ones((4, 6, 6), complex) * np.array([1.0, 1.1, 5.0, 1.0])[:, None, None]
    frf = Frf(f, h, "multisine")
    notes = frf.fill_notes(np.array([6.0, 5.5, 6.5, 7.8, 9.0]), np.array([7.5, 7.5]))
    assert [n.method for n in notes] == ["measured", "interpolated", "interpolated",
                                         "interpolated", "outside"]
    assert notes[1].note == "interpolated between 5 and 6 Hz" and not notes[1].flagged
    assert notes[2].flagged and "changes x4.55" in notes[2].note  # |H| jumps 6 -> 7 Hz
    assert notes[3].flagged and notes[3].modes_between_hz == [7.5]
    assert "mode at 7.5 Hz between" in notes[3].note
    assert notes[3].to_dict()["f0_hz"] == 7.0 and notes[3].to_dict()["f1_hz"] == 8.0


def test_modes_stated_without_a_model_refine_the_grid_too():
    """A plant that states only its modes (no model): lines around each in-band mode with
    the default damping ratio, a window of several base periods, a settle of
    multisine_mode_settle_tau time constants."""
    from microvib.controller.core.plc import Plc
    from microvib.controller.core.settings import PlcSettings
    from tests.controller.fakes import plant_info

    info = plant_info()
    modes = [m.ModeInfo(n=1, freq_hz=2.0, dominant="x", description=""),
             m.ModeInfo(n=2, freq_hz=6.3, dominant="z", description="")]
    info = m.PlantInfo(**{**{f: getattr(info, f) for f in info.__struct_fields__},
                          "modes": modes})
    plc = Plc(PlcSettings(), 250)
    plc.configure(info)
    cfg = plc._ident_config("multisine")
    near = cfg.freqs_hz[np.abs(cfg.freqs_hz - 6.3) <= 4 * 0.02 * 6.3]
    assert near.tolist() == [6.0, 6.25, 6.5, 6.75]
    assert cfg.window_ticks == 4 * cfg.base_period_ticks
    tau_s = 1.0 / (2 * np.pi * 6.3 * 0.02)
    assert cfg.settle_ticks == round(7.0 * tau_s * 5000)
    plain = Plc(PlcSettings(), 250)
    plain.configure(plant_info())
    assert plain._ident_config("multisine").window_ticks == 0  # the paper rig: as before
