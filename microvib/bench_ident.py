"""FRF identification benchmark: stepped (the paper's) vs orthogonal multisine.

In process: the controller's PLC core <-> plant_sim's Plant (nonlinear) -> the DAQ's
accel6 reduction -> the PLC, W blocks in flight as in the lab (no transport, same ticks).
Both methods identify the full 6 x 6 FRF at the same >= 60 lines over 5-300 Hz on the
ideal rig (noise, quantisation, misalignment and per-leg spread off) and are compared
with `frf_model` of that rig, element by element, in % of the column's norm.

Keys:
- ident_multisine_emulated_s / ident_multisine_max_err_pct: the controller's default
  multisine plan (64 lines).
- ident_stepped_emulated_s / ident_stepped_max_err_pct: the cheapest stepped plan (of a
  ladder of settle times and periods) whose error is no worse than the multisine's, i.e.
  the time the stepped method needs for the same accuracy (full mode). quick: the
  cheapest rung, timed by the plan alone (error not measured: NaN), a lower bound.
  Measured here: 64 lines, multisine 48 s at 0.12 % (the level probe takes 18 s), stepped
  1166 s (2 s settle, 10 periods, Hann) at 0.11 %; cheaper stepped rungs miss.
- ident_time_ratio: stepped / multisine emulated time.
- ident_multisine_max_err_pct_default_rig: the multisine on the default rig (noise,
  spread, misalignment on) against frf_model of the as-built rig, measured on the true
  accel6 (the plant's, not the DAQ's, so the sensors' misalignment, unknown to the model,
  is excluded); ..._daq_pct: through the DAQ reduction (includes the misalignment).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from microvib.controller.core.frf import Frf
from microvib.controller.core.ident import stepped_plan
from microvib.controller.core.plc import Plc
from microvib.controller.core.settings import PlcSettings
from microvib.daq.core.channels import ChannelTable
from microvib.daq.core.pipeline import Accel6Pipeline
from microvib.plant_sim.core import info as plant_info_mod
from microvib.plant_sim.core.linear import frf_model
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import Rig
from microvib.plant_sim.rig_file import load_rig
from microvib.proto import messages as m
from microvib.proto.states import Seq

FS = m.TICK_RATE_HZ


@dataclass
class SimLoop:
    """Plc.drive -> Plant.step_block -> accel6 (DAQ reduction, or the plant's true accel
    with true_accel) -> Plc.feedback, `window` blocks in flight, block `block` ticks."""

    rig: Rig
    kind: str = "nonlinear"
    settings: PlcSettings = field(default_factory=PlcSettings)
    block: int = 250
    window: int = 4
    true_accel: bool = False

    def __post_init__(self) -> None:
        self.plant = Plant(self.rig, kind=self.kind, max_block=self.block)  # type: ignore[arg-type]
        self.info = plant_info_mod.plant_info(self.rig, self.kind)
        self.daq = Accel6Pipeline(ChannelTable.from_channels(self.info.channels))
        self.plc = Plc(self.settings, self.block, FS)
        self.k = 0
        self.out = np.zeros((self.block, 6))
        self.volts = np.zeros((self.block, self.plant.n_channels))
        self.fapp = np.zeros((self.block, 6))
        self.inflight: deque[tuple[int, np.ndarray]] = deque()
        self.valid, self.drop_feedback = True, False
        self.max_force, self.endstop_legs, self.saturated_legs = 0.0, 0, 0
        self.plc.configure(self.info)
        self.step(self.window + 2)

    def step(self, n_blocks: int = 1) -> None:
        for _ in range(n_blocks):
            self.plc.drive(self.k, self.out)
            self.max_force = max(self.max_force, float(np.abs(self.out).max()))
            flags = self.plant.step_block(self.k, self.out, self.volts, self.fapp)
            self.endstop_legs |= flags.endstop_legs
            self.saturated_legs |= flags.saturated_legs
            if self.true_accel:
                accel = self.plant.accel_true[:self.block].copy()
            else:
                accel = self.daq.process(self.k, self.volts)[0].copy()
            self.inflight.append((self.k, accel))
            self.k += self.block
            if len(self.inflight) >= self.window:
                k0, a = self.inflight.popleft()
                if not self.drop_feedback:
                    self.plc.feedback(k0, a, self.valid)

    def run_until(self, pred, max_s: float) -> bool:
        """Step until pred() (checked every block); False on timeout (emulated max_s)."""
        for _ in range(int(max_s * FS / self.block)):
            if pred():
                return True
            self.step()
        return bool(pred())

    def seconds(self, s: float) -> None:
        self.step(round(s * FS / self.block))

    def command(self, cmd: object) -> m.CmdReply:
        return self.plc.command(cmd, self.k)

    def identify(self, method: str) -> Frf:
        reply = self.command(m.Identify(method=method))  # type: ignore[arg-type]
        if not reply.ok:
            raise RuntimeError(reply.error)
        self.run_until(lambda: self.plc.seq != Seq.IDENTIFYING, 20_000)
        if self.plc.frf is None:
            raise RuntimeError(f"identification failed: {self.plc.fault_cause}")
        return self.plc.frf


def col_err_pct(h: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Per element |H - H_ref| in % of the reference column's norm, (n, 6, 6)."""
    return 100 * np.abs(h - ref) / np.linalg.norm(ref, axis=1)[:, None, :]


def _stepped_on_grid(rig: Rig, freqs_hz: np.ndarray, settle_s: float, periods: int,
                     run: bool = True) -> tuple[float, float]:
    """Stepped identification at freqs_hz: (emulated s, max error % vs frf_model; NaN
    when only planned). The plan runs on the PLC's engine like an Identify command."""
    loop = SimLoop(rig)
    plc = loop.plc
    cfg = plc._ident_config("stepped")
    cfg = type(cfg)(**{**cfg.__dict__, "freqs_hz": np.asarray(freqs_hz, float),
                       "settle_ticks": round(settle_s * FS), "periods": periods})
    if not run:
        return _plan_seconds(stepped_plan(cfg), cfg), float("nan")
    plc.engine.start(stepped_plan(cfg), loop.k)
    loop.run_until(lambda: plc.engine.result is not None, 20_000)
    frf: Frf = plc.engine.result
    return frf.emulated_s, float(col_err_pct(frf.h, frf_model(rig, frf.freqs_hz)).max())


def _plan_seconds(plan, cfg) -> float:
    """Dry run of an open-loop plan (answers every Wait with a dummy response)."""
    from microvib.controller.core.engine import Measurement, Segment, Wait

    k, answer, begin, end = 0, None, None, 0
    try:
        while True:
            instr = plan.send(answer)
            if isinstance(instr, Wait):
                for h in instr.handles:
                    h.done = True
                    h.phasors = np.full((len(h.freqs_hz), 6), 1e-3, complex)
                answer = instr.handles
                continue
            assert isinstance(instr, Segment)
            answer = [Measurement(k + w.offset, k + w.offset + w.ticks, w.freqs_hz, w.tag)
                      for w in instr.windows]
            if answer:
                begin = k if begin is None else begin
                end = max([end] + [h.kb for h in answer])
            k += max(instr.hold, instr.blend)
    except StopIteration:
        return (end - (begin or 0)) / cfg.fs


# The stepped ladder, cheapest first: (settle s, periods).
LADDER = ((0.5, 5), (1.0, 5), (1.0, 10), (2.0, 10), (3.0, 20), (4.0, 20))


def run_bench(quick: bool = False) -> dict[str, float]:
    ideal = load_rig(None).ideal()
    ms = SimLoop(ideal).identify("multisine")
    ms_err = float(col_err_pct(ms.h, frf_model(ideal, ms.freqs_hz)).max())
    out = {"ident_multisine_emulated_s": ms.emulated_s, "ident_multisine_max_err_pct": ms_err,
           "ident_multisine_lines": float(len(ms.freqs_hz))}
    if quick:
        t_st, e_st = _stepped_on_grid(ideal, ms.freqs_hz, *LADDER[0], run=False)
    else:
        for settle_s, periods in LADDER:
            t_st, e_st = _stepped_on_grid(ideal, ms.freqs_hz, settle_s, periods)
            if e_st <= ms_err:
                break
        default = load_rig(None)
        for true_accel, key in ((True, ""), (False, "_daq")):
            frf = SimLoop(default, true_accel=true_accel).identify("multisine")
            out[f"ident_multisine_max_err_pct_default_rig{key}"] = float(
                col_err_pct(frf.h, frf_model(default, frf.freqs_hz)).max())
    out.update(ident_stepped_emulated_s=t_st, ident_stepped_max_err_pct=e_st,
               ident_time_ratio=t_st / ms.emulated_s)
    return out


__all__ = ["SimLoop", "col_err_pct", "run_bench"]
