"""Line estimates: amplitude (peak) and phase per axis at each active line.

Synchronous demodulation over an integer number of periods, with the cosine reference
at t = k / fs (k the absolute tick): x[k] = A cos(2 pi f k / fs + phi) gives exactly A and
phi when the window holds whole periods. With several lines, the window is chosen so that
it holds whole periods of EVERY line when such a window exists up to max_window_s (for the
paper's Table 5, 20/150/300 Hz, any multiple of 0.1 s): then the lines do not leak into
each other at all. Otherwise each line gets its own whole-period window (leakage between
lines then falls off as 1 / (pi df T)).

Noise: white noise of density n (SI/sqrt(Hz)) on an axis gives each of the in-phase and
quadrature estimates a standard deviation n / sqrt(T) over a window of T seconds; the
amplitude of a line well above the noise has that spread too (`line_sigma`).
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np


def _cycles(freq_hz: float, n_ticks: int, fs: int) -> float:
    return freq_hz * n_ticks / fs


def common_window_ticks(freqs_hz: list[float] | tuple[float, ...], fs: int, max_ticks: int,
                        tol_cycles: float = 1e-6) -> int | None:
    """The smallest N <= max_ticks holding a whole number of periods of every line, or None."""
    if not freqs_hz:
        return None
    n = np.arange(1, max_ticks + 1, dtype=np.float64)
    ok = np.ones(max_ticks, dtype=bool)
    for f in freqs_hz:
        c = f * n / fs
        ok &= np.abs(c - np.round(c)) <= tol_cycles
        ok &= c >= 0.5  # at least one period
    hits = np.flatnonzero(ok)
    return int(hits[0] + 1) if len(hits) else None


@dataclass(frozen=True)
class LineWindow:
    """Window for one line: n_ticks ticks holding n_periods whole periods."""

    freq_hz: float
    n_ticks: int
    n_periods: int


class LinePlan:
    """The windows for a set of active lines, given how many contiguous ticks exist.

    freqs_hz: active lines, Hz. window_s: the target window; max_window_s: the longest
    window searched for a common whole-period length.
    """

    def __init__(self, freqs_hz: list[float] | tuple[float, ...], fs: int,
                 window_s: float = 1.0, max_window_s: float = 10.0) -> None:
        self.freqs_hz = tuple(float(f) for f in freqs_hz)
        self.fs = fs
        self.target_ticks = max(1, round(window_s * fs))
        self.max_ticks = max(self.target_ticks, round(max_window_s * fs))
        self.base_ticks = common_window_ticks(self.freqs_hz, fs, self.max_ticks)

    def windows(self, available_ticks: int) -> list[LineWindow]:
        """Per-line windows fitting in `available_ticks`; lines that do not fit are left out."""
        if self.base_ticks is not None:
            mult = min(max(1, self.target_ticks // self.base_ticks),
                       available_ticks // self.base_ticks)
            if mult < 1:
                return []
            n = self.base_ticks * mult
            return [LineWindow(f, n, round(_cycles(f, n, self.fs))) for f in self.freqs_hz]
        limit = min(available_ticks, self.target_ticks)
        out: list[LineWindow] = []
        for f in self.freqs_hz:
            periods = int(np.floor(_cycles(f, limit, self.fs) + 1e-9))
            n = round(periods * self.fs / f) if periods >= 1 else 0
            if 1 <= n <= available_ticks:
                out.append(LineWindow(f, n, periods))
        return out

    @property
    def needed_ticks(self) -> int:
        """Contiguous ticks needed before every line has its full window."""
        if self.base_ticks is not None:
            return self.base_ticks * max(1, self.target_ticks // self.base_ticks)
        return max((w.n_ticks for w in self.windows(self.target_ticks)), default=0)


def phase_at(freq_hz: float, k: int, fs: int) -> float:
    """2 pi f k / fs reduced modulo 2 pi, exactly (no loss at large k), rad."""
    cycles = Fraction(freq_hz) * k / fs
    return 2.0 * np.pi * float(cycles - (cycles.numerator // cycles.denominator))


def demodulate(x: np.ndarray, k_start: int, freq_hz: float, fs: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude (peak) and phase (rad) of x (N, D) at freq_hz; x[n] is tick k_start + n.

    Returns two (D,) arrays; phase in (-pi, pi], cosine reference at t = k / fs.
    """
    n = x.shape[0]
    theta = phase_at(freq_hz, k_start, fs) + (2.0 * np.pi * freq_hz / fs) * np.arange(n)
    ref = np.stack([np.cos(theta), np.sin(theta)])  # (2, N)
    iq = (2.0 / n) * (ref @ x)  # (2, D): I = A cos(phi), Q = -A sin(phi)
    return np.hypot(iq[0], iq[1]), np.arctan2(-iq[1], iq[0])


@dataclass(frozen=True)
class LineResult:
    """One line's estimate: amplitude (6,) SI peak, phase (6,) rad, over n_periods."""

    freq_hz: float
    amplitude: np.ndarray
    phase_rad: np.ndarray
    n_periods: int
    n_ticks: int


def estimate_lines(plan: LinePlan, x: np.ndarray, k_end: int) -> list[LineResult]:
    """Estimates for every line that fits in x (N, 6), whose last row is tick k_end - 1."""
    out = []
    for w in plan.windows(x.shape[0]):
        seg = x[x.shape[0] - w.n_ticks:]
        amp, ph = demodulate(seg, k_end - w.n_ticks, w.freq_hz, plan.fs)
        out.append(LineResult(w.freq_hz, amp, ph, w.n_periods, w.n_ticks))
    return out


def line_sigma(matrix_m_s2: np.ndarray, noise_density_m_s2_rthz: np.ndarray,
               window_s: float) -> np.ndarray:
    """(6,) predicted standard deviation of a line's amplitude estimate per axis (SI).

    matrix_m_s2: (6, n) reduction on calibrated channels; noise_density: (n,) white,
    independent per channel. The axis noise density is sqrt(sum_j P_ij^2 n_j^2).
    """
    axis_density = np.sqrt((matrix_m_s2**2) @ (noise_density_m_s2_rthz**2))
    return axis_density / np.sqrt(window_s)
