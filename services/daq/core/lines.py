"""Line estimates for the DAQ's `daq/lines` stream: the shared joint least-squares fit.

The estimator is proto.estimation's (the same as the PLC's monitor and the results): all
active lines, DC and a linear drift fitted jointly over the newest window of accel6, so
lines whose frequencies share no whole-period window do not leak into each other. Each
estimate carries its standard uncertainty (noise from the fit's residual, calibration from
the channel tolerances through the reduction).

Noise: white noise of density n (SI/sqrt(Hz)) on an axis gives each of the in-phase and
quadrature estimates a standard deviation n / sqrt(T) over a window of T seconds; the
amplitude of a line well above the noise has that spread too (`line_sigma`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from microvib.proto import estimation as est


class LinePlan:
    """The window for a set of active lines: the newest window_s seconds of accel6.

    freqs_hz: active lines, Hz (on the micro-hertz grid of the PLC's oscillators);
    taper: the fit's weighting ("rect" or "hann", as the PLC's test windows); harmonics:
    the lines' harmonics 2..n are fitted beside them and dropped (1: none), as the PLC's."""

    def __init__(self, freqs_hz: list[float] | tuple[float, ...], fs: int,
                 window_s: float = 1.0, taper: str = "rect", harmonics: int = 1) -> None:
        self.freqs_hz = est.quantised_hz(freqs_hz)
        self.fs = fs
        self.needed_ticks = max(1, round(window_s * fs))
        self.taper = taper
        self.nuisance_hz = est.harmonics(self.freqs_hz, harmonics, 0.5 * fs,
                                       window_s=self.needed_ticks / fs)


@dataclass(frozen=True)
class LineResult:
    """One line's estimate over the window: amplitude (6,) SI peak, phase (6,) rad,
    uncertainty (6,) SI standard (noise and calibration), over n_ticks."""

    freq_hz: float
    amplitude: np.ndarray
    phase_rad: np.ndarray
    uncertainty: np.ndarray
    n_periods: int
    n_ticks: int


def estimate_lines(plan: LinePlan, x: np.ndarray, k_end: int,
                   budget: est.CalibrationBudget | None = None) -> list[LineResult]:
    """Estimates of every line over the newest plan.needed_ticks rows of x (N, 6), whose
    last row is tick k_end - 1; none while fewer ticks exist. budget: the calibration
    budget (reduction.calibration_budget), None for the noise part only."""
    n = plan.needed_ticks
    if x.shape[0] < n or not len(plan.freqs_hz):
        return []
    fitted = np.concatenate([plan.freqs_hz, plan.nuisance_hz])
    fit = est.fit_lines(x[x.shape[0] - n:], k_end - n, fitted, plan.fs, plan.taper)
    lines = len(plan.freqs_hz)
    phasors = fit.phasors[:lines]
    u = np.nan_to_num(fit.u_noise[:lines], nan=np.inf)
    if budget is not None:
        u = np.hypot(u, budget.uncertainty(phasors))
    periods = np.floor(plan.freqs_hz * n / plan.fs).astype(int)
    return [LineResult(float(f), np.abs(phasors[i]), np.angle(phasors[i]), u[i],
                       int(periods[i]), n) for i, f in enumerate(plan.freqs_hz)]


def line_sigma(matrix_m_s2: np.ndarray, noise_density_m_s2_rthz: np.ndarray,
               window_s: float) -> np.ndarray:
    """(6,) predicted standard deviation of a line's amplitude estimate per axis (SI).

    matrix_m_s2: (6, n) reduction on calibrated channels; noise_density: (n,) white,
    independent per channel. The axis noise density is sqrt(sum_j P_ij^2 n_j^2).
    """
    axis_density = np.sqrt((matrix_m_s2**2) @ (noise_density_m_s2_rthz**2))
    result: np.ndarray = axis_density / np.sqrt(window_s)
    return result
