"""Sine tests on a Plant in-process: model-based drive, demodulation, harmonics.

Used by the tests (linear vs nonlinear at the paper's test levels) and by anyone who wants
to drive the emulated rig without the lab. Pure: no clock, no files.

    f = line_forces(rig, freq_hz, target)        # F0 = H^-1 A (frf_model, the paper's eq. 14)
    acc = run(plant, synthesize({freq_hz: f}, n_ticks, ramp_ticks))
    a = demodulate(acc, freq_hz, start_tick)     # complex amplitude per DOF, (6,)
"""

from __future__ import annotations

import numpy as np

from microvib.plant_sim.core.linear import frf_model
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import Rig
from microvib.proto.messages import TICK_RATE_HZ


def line_forces(rig: Rig, freq_hz: float, target: np.ndarray) -> np.ndarray:
    """Complex leg force amplitudes (6,) N that give the complex acceleration `target` (6,)
    (m/s^2, rad/s^2, peak) at O in the model: F0 = H(f)^-1 A."""
    return np.linalg.solve(frf_model(rig, [freq_hz])[0], np.asarray(target, complex))


def synthesize(lines: dict[float, np.ndarray], n_ticks: int, ramp_ticks: int) -> np.ndarray:
    """Leg forces (n_ticks, 6) N: sum over lines of Re(F e^{j w t_k}), cosine ramp-up."""
    k = np.arange(n_ticks)
    t = k / TICK_RATE_HZ
    out = np.zeros((n_ticks, 6))
    for f, amp in lines.items():
        out += np.real(np.exp(2j * np.pi * f * t)[:, None] * np.asarray(amp)[None, :])
    if ramp_ticks > 0:
        r = np.minimum(k / ramp_ticks, 1.0)
        out *= (0.5 - 0.5 * np.cos(np.pi * r))[:, None]
    return out


def run(plant: Plant, forces: np.ndarray, block_ticks: int = 500) -> np.ndarray:
    """Drive `plant` with forces (N, 6) from tick 0; returns the true [a_O, alpha] (N, 6)."""
    n = forces.shape[0]
    acc = np.zeros((n, 6))
    volts = np.zeros((block_ticks, plant.n_channels))
    fapp = np.zeros((block_ticks, 6))
    for k0 in range(0, n, block_ticks):
        b = min(block_ticks, n - k0)
        plant.step_block(k0, forces[k0:k0 + b], volts[:b], fapp[:b])
        acc[k0:k0 + b] = plant.accel_true[:b]
    return acc


def demodulate(signal: np.ndarray, freq_hz: float, start_tick: int,
               n_ticks: int | None = None) -> np.ndarray:
    """Complex amplitude (peak; phase vs cos(w t_k)) at freq_hz of signal (N, C) over the
    largest whole number of periods in [start_tick, start_tick + n_ticks)."""
    n_avail = signal.shape[0] - start_tick if n_ticks is None else n_ticks
    period = TICK_RATE_HZ / freq_hz
    n = round(np.floor(n_avail / period) * period)
    k = np.arange(start_tick, start_tick + n)
    ref = np.exp(-2j * np.pi * freq_hz * k / TICK_RATE_HZ)
    result: np.ndarray = 2.0 * (signal[start_tick:start_tick + n] * ref[:, None]).mean(axis=0)
    return result


def harmonics(signal: np.ndarray, freq_hz: float, start_tick: int, orders: int = 4
              ) -> np.ndarray:
    """|amplitude| (orders, C) of harmonics 1..orders of freq_hz (same window rules)."""
    return np.array([np.abs(demodulate(signal, h * freq_hz, start_tick))
                     for h in range(1, orders + 1)])
