"""The DAQ's line estimates: joint fit, no leakage, and the noise spread they show and state."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from microvib.daq.core.channels import ChannelTable
from microvib.daq.core.lines import LinePlan, estimate_lines, line_sigma
from microvib.daq.core.pipeline import Accel6Pipeline
from microvib.proto.estimation import fit_lines, phase_at
from tests.daq.helpers import FS, MG, rigid_motion, sensor_volts, triax_channels

TABLE5 = [
    (20.0, np.array([3, 3, 3, 0, 0, 0]) * MG + np.array([0, 0, 0, 0.3, 0.5, 0.6]),
     [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]),
    (150.0, np.array([3, 2, 1, 0, 0, 0]) * MG + np.array([0, 0, 0, 0.35, 0.4, 0.45]),
     [0.6, 0.5, 0.4, 0.3, 0.2, 0.1]),
    (300.0, np.array([1, 2, 3, 0, 0, 0]) * MG + np.array([0, 0, 0, 0.4, 0.4, 0.4]),
     [-1, -2, -3, 3, 2, 1]),
]


def test_window_is_the_newest_window_s() -> None:
    plan = LinePlan([20.0, 150.0, 300.0], FS, window_s=1.0)
    assert plan.needed_ticks == 5000
    assert estimate_lines(plan, np.zeros((4999, 6)), 4999) == []


def test_incommensurate_lines_do_not_leak() -> None:
    """7.4535 Hz (1 mg) beside 33 Hz (50 mg): no common whole-period window exists; the
    joint fit finds both exactly, and states their noise-free uncertainty as ~0."""
    k0 = 98_765
    lines = [(7.4535, np.array([1, 0, 0, 0, 0, 0]) * MG, [0.3] * 6),
             (33.0, np.array([0, 50, 0, 0, 0, 0]) * MG, [1.0] * 6)]
    acc, _ = rigid_motion(k0, 5000, lines)
    res = estimate_lines(LinePlan([f for f, _, _ in lines], FS), acc, k0 + 5000)
    for r, (_, amp, _) in zip(res, lines, strict=True):
        assert_allclose(r.amplitude, amp, atol=1e-9 * MG)
        assert np.all(r.uncertainty < 1e-6 * MG)


def test_phase_reference_is_exact_at_large_tick_counts() -> None:
    k = 10**12 + 3
    assert phase_at(150.0, k, FS) == pytest.approx(2 * np.pi * ((150 * k) % FS) / FS)
    assert 0 <= phase_at(0.1, -7, FS) < 2 * np.pi


def test_multiline_amplitude_and_phase_are_exact() -> None:
    k0 = 123_457
    acc, _ = rigid_motion(k0, 5000, TABLE5)
    plan = LinePlan([f for f, _, _ in TABLE5], FS)
    res = estimate_lines(plan, acc, k0 + 5000)
    for r, (f, amp, ph) in zip(res, TABLE5, strict=True):
        assert r.freq_hz == f and r.n_ticks == 5000
        assert_allclose(r.amplitude, amp, rtol=1e-9)
        assert_allclose(np.angle(np.exp(1j * (r.phase_rad - np.asarray(ph)))), 0, atol=1e-9)


def test_phase_convention_cosine_at_k_over_fs() -> None:
    k0 = 777
    t = (k0 + np.arange(1000)) / FS
    x = (2.0 * np.cos(2 * np.pi * 50 * t + 0.7))[:, None]
    fit = fit_lines(x, k0, np.array([50.0]), FS)
    assert_allclose([abs(fit.phasors[0, 0]), np.angle(fit.phasors[0, 0])], [2.0, 0.7],
                    rtol=1e-12)


def test_noise_spread_of_line_estimates_matches_the_density() -> None:
    """Acceptance: the spread of the line estimates matches what the noise density predicts
    within 20 %."""
    density = 3e-4  # (m/s^2)/sqrt(Hz) per channel
    table = ChannelTable.from_channels(triax_channels(noise=density))
    pipe = Accel6Pipeline(table)
    lines = [(20.0, np.array([5, 5, 5, 0, 0, 0]) * MG + np.array([0, 0, 0, .5, .5, .5]),
              [0.0] * 6)]
    sigma_v = density * np.sqrt(FS / 2) * table.sensitivity_v_per_m_s2
    rng = np.random.default_rng(42)
    plan = LinePlan([20.0], FS, window_s=0.5)
    n_win, n = 150, 2500
    amps, stated = np.empty((n_win, 6)), np.empty((n_win, 6))
    for i in range(n_win):
        k0 = i * n
        acc, w = rigid_motion(k0, n, lines)
        volts = sensor_volts(table, acc, w) + rng.normal(size=(n, 12)) * sigma_v
        out, _ = pipe.process(k0, volts)
        (r,) = estimate_lines(plan, out, k0 + n)
        amps[i], stated[i] = r.amplitude, r.uncertainty
    predicted = line_sigma(pipe.reduction.matrix_m_s2, table.noise_density_m_s2_rthz, 0.5)
    measured = amps.std(axis=0, ddof=1)
    assert_allclose(measured, predicted, rtol=0.2)
    assert_allclose(stated.mean(axis=0), predicted, rtol=0.1)  # the fit states it too
    assert_allclose(amps.mean(axis=0), lines[0][1], rtol=0.02)
