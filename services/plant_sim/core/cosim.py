"""Co-simulation of the paper's Section 3.2: eq. (9) forces into two engines.

For each line of Table 2 the target acceleration at O (zero phase on every axis: Table 2
gives amplitudes only) goes through eq. (9) (`inverse_dynamics.line_forces_n`) to complex
leg forces; those are synthesised tick by tick at 5 kHz with a cosine ramp-in and drive
an engine (our nonlinear plant, the MuJoCo model, anything with `step_block`). The steady
state is demodulated over an integer number of periods and compared with the target.

Why a Hann window over the integer-period record: it rejects DC and every harmonic of the
line exactly (as a rectangular window does) and also suppresses the small residue of the
suspension modes (1.6-4.2 Hz, lightly damped) that the ramp leaves, which a rectangular
window leaks at a few % of its size. Above the suspension modes that residue is small in
acceleration anyway (about f_n/f of the target at worst), so a short ramp and settle
suffice: on the paper rig 0.16 s per line measures the same amplitudes to 5e-6 as 2.5 s
(the default timing was checked against ramp 0.5 s, settle 1 s, window 1 s).

Acceptance rule (issue 3): each axis within `tol` of its target, where an axis whose target
is under a tenth of the largest target of its kind (translation, rotation) on that line is
judged relative to that largest target.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from microvib.plant_sim.core.inverse_dynamics import amplifier_command_n, rig_line_forces_n
from microvib.plant_sim.core.mujoco_model import MujocoHexapod, spec_from_rig
from microvib.plant_sim.core.plant import Plant, PlantKind
from microvib.plant_sim.core.rig import Rig

MM_S2 = 1e-3  # m/s^2 per mm/s^2

# Table 2: frequency (Hz), [Ax Ay Az] mm/s^2, [Arx Ary Arz] rad/s^2.
TABLE2 = (
    (40.0, (1.0, 5.0, 2.0), (0.03, 0.01, 0.08)),
    (60.0, (3.0, 4.0, 4.0), (0.02, 0.02, 0.04)),
    (120.0, (8.0, 3.0, 6.0), (0.04, 0.03, 0.05)),
)


def table2_lines() -> tuple[np.ndarray, np.ndarray]:
    """Table 2 in SI: freqs_hz (3,), accel (3, 6) real amplitudes (m/s^2, rad/s^2)."""
    freqs = np.array([row[0] for row in TABLE2])
    accel = np.array([[*(v * MM_S2 for v in row[1]), *row[2]] for row in TABLE2])
    return freqs, accel


class BlockEngine(Protocol):
    """Anything driven by held leg forces that reports the acceleration at O per tick."""

    def reset(self) -> None: ...

    def step_block(self, force_cmd_n: np.ndarray, accel_out: np.ndarray) -> None:
        """force_cmd_n (B, 6) N per tick; accel_out (B, 6) written: O, SI, base frame."""


class CosimSettings(BaseModel):
    """Timing of one line's run (emulated seconds at the tick rate)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    tick_hz: float = Field(5000.0, gt=0, description="task rate, Hz")
    ramp_s: float = Field(0.04, ge=0, description="cosine ramp-in duration, s")
    settle_s: float = Field(0.02, ge=0, description="hold after the ramp before measuring, s")
    window_s: float = Field(0.1, gt=0, description="minimum demodulation window, s")
    block: int = Field(250, ge=1, le=100000, description="ticks per step_block call")
    tol: float = Field(0.01, gt=0, lt=1, description="acceptance, relative")


def periods_ticks(freq_hz: float, tick_hz: float, min_ticks: int) -> int:
    """Smallest tick count >= min_ticks spanning an integer number (>= 2) of periods.

    Exact for rational freq_hz / tick_hz with a small denominator (60 Hz at 5 kHz: 3 periods
    in 250 ticks); otherwise the nearest tick count to whole periods.
    """
    ratio = Fraction(tick_hz / freq_hz).limit_denominator(1000)
    if abs(float(ratio) - tick_hz / freq_hz) > 1e-9 * tick_hz / freq_hz:
        n_periods = max(2, int(np.ceil(min_ticks * freq_hz / tick_hz)))
        return round(n_periods * tick_hz / freq_hz)
    unit_ticks, unit_periods = ratio.numerator, ratio.denominator
    n_units = max(int(np.ceil(min_ticks / unit_ticks)), int(np.ceil(2 / unit_periods)), 1)
    return n_units * unit_ticks


def synthesise(
    force_n: np.ndarray, freq_hz: float, k0: int, n: int, tick_hz: float, ramp_ticks: int
) -> np.ndarray:
    """Leg forces (n, 6) at ticks k0..k0+n-1: Re(F e^{jwt}) times a cosine ramp-in."""
    k = np.arange(k0, k0 + n)
    phase = np.exp(1j * 2.0 * np.pi * freq_hz * k / tick_hz)
    out: np.ndarray = np.real(phase[:, None] * np.asarray(force_n, dtype=complex)[None, :])
    if ramp_ticks > 0:
        ramp = 0.5 * (1.0 - np.cos(np.pi * np.clip(k / ramp_ticks, 0.0, 1.0)))
        out *= ramp[:, None]
    return out


def demodulate(x: np.ndarray, freq_hz: float, k0: int, tick_hz: float) -> np.ndarray:
    """Complex amplitudes (C,) of the line freq_hz in x (N, C) sampled at ticks k0..k0+N-1.

    Periodic Hann window; x should span an integer number (>= 2) of periods.
    """
    n = x.shape[0]
    k = np.arange(k0, k0 + n)
    window = 0.5 * (1.0 - np.cos(2.0 * np.pi * np.arange(n) / n))
    ref = window * np.exp(-1j * 2.0 * np.pi * freq_hz * k / tick_hz)
    result: np.ndarray = 2.0 * (ref @ x) / window.sum()
    return result


def run_line(
    engine: BlockEngine, force_cmd_n: np.ndarray, freq_hz: float, settings: CosimSettings
) -> np.ndarray:
    """Drive one line (complex command amplitudes (6,)) and return accel amplitudes (6,)."""
    fs = settings.tick_hz
    ramp = round(settings.ramp_s * fs)
    start = ramp + round(settings.settle_s * fs)
    n_win = periods_ticks(freq_hz, fs, round(settings.window_s * fs))
    total = start + n_win
    accel = np.empty((total, 6))
    engine.reset()
    for k0 in range(0, total, settings.block):
        n = min(settings.block, total - k0)
        force = synthesise(force_cmd_n, freq_hz, k0, n, fs, ramp)
        engine.step_block(force, accel[k0:k0 + n])
    return demodulate(accel[start:], freq_hz, start, fs)


def judged_errors(target: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """Relative amplitude errors (..., 6) under the acceptance rule (see module docstring).

    target, measured: amplitudes (..., 6), [translations, rotations].
    """
    target = np.abs(np.asarray(target, dtype=float))
    err = np.abs(np.abs(measured) - target)
    ref = np.empty_like(target)
    for sl in (slice(0, 3), slice(3, 6)):
        largest = np.max(target[..., sl], axis=-1, keepdims=True)
        ref[..., sl] = np.where(target[..., sl] < 0.1 * largest, largest, target[..., sl])
    result: np.ndarray = err / ref
    return result


@dataclass(frozen=True)
class CosimLine:
    """One line's outcome: amplitudes (6,) SI, and the judged relative errors (6,)."""

    freq_hz: float
    target: np.ndarray
    force_n: np.ndarray
    measured: dict[str, np.ndarray]
    errors: dict[str, np.ndarray]


def cosim_lines(
    freqs_hz: np.ndarray,
    accel: np.ndarray,
    forces_n: np.ndarray,
    engines: dict[str, tuple[BlockEngine, np.ndarray]],
    settings: CosimSettings,
) -> list[CosimLine]:
    """Run each line (freqs_hz (L,), accel (L, 6), eq. (9) forces (L, 6)) on every engine.

    engines: name -> (engine, command forces (L, 6) for it; the eq. (9) forces, possibly
    pre-compensated for that engine's amplifier).
    """
    lines = []
    for i, freq in enumerate(freqs_hz):
        measured = {name: np.abs(run_line(eng, cmd[i], float(freq), settings))
                    for name, (eng, cmd) in engines.items()}
        errors = {name: judged_errors(accel[i], amp) for name, amp in measured.items()}
        lines.append(CosimLine(float(freq), np.abs(accel[i]), forces_n[i], measured, errors))
    return lines


class PlantEngine:
    """Our `Plant` as a BlockEngine: the true acceleration at O, ticks counted from reset."""

    def __init__(self, rig: Rig, kind: PlantKind = "nonlinear", max_block: int = 1000) -> None:
        self.plant = Plant(rig, kind=kind, max_block=max_block)
        self._volts = np.zeros((max_block, self.plant.n_channels))
        self._force = np.zeros((max_block, 6))
        self._k = 0

    def reset(self) -> None:
        self.plant.reset()
        self._k = 0

    def step_block(self, force_cmd_n: np.ndarray, accel_out: np.ndarray) -> None:
        n = force_cmd_n.shape[0]
        self.plant.step_block(self._k, force_cmd_n, self._volts[:n], self._force[:n])
        accel_out[:] = self.plant.accel_true[:n]
        self._k += n


def run_table2(
    rig: Rig, settings: CosimSettings | None = None, compensate_amplifier: bool = True
) -> list[CosimLine]:
    """Table 2 on `rig` (noise, quantisation, misalignment and spread off): eq. (9) forces
    from the rig's linear model into our nonlinear plant ("plant") and MuJoCo ("mujoco").

    compensate_amplifier: pre-compensate the first-order amplifier in the commands (both
    engines model it); False drives the bare eq. (9) forces, as the paper does.
    """
    settings = settings or CosimSettings()
    ideal = rig.ideal()
    freqs, accel = table2_lines()
    forces = rig_line_forces_n(ideal, freqs, accel)
    bandwidth = ideal.actuator.amplifier_bandwidth_hz if compensate_amplifier else None
    tick_s = 1.0 / settings.tick_hz
    cmd = amplifier_command_n(forces, freqs, bandwidth, tick_s)
    engines: dict[str, tuple[BlockEngine, np.ndarray]] = {
        "plant": (PlantEngine(ideal, max_block=settings.block), cmd),
        "mujoco": (MujocoHexapod(spec_from_rig(ideal, tick_s=tick_s)), cmd),
    }
    return cosim_lines(freqs, accel, forces, engines, settings)
