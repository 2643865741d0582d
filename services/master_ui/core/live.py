"""Live-plot data, pure: a ring of the decimated accel6 stream, peak-preserving reduction
of time series and spectra to a bounded number of points, and which run-control buttons
apply in which sequencer state."""

from __future__ import annotations

import math

import numpy as np

from microvib.master_ui.core.units import SCALE_SI
from microvib.proto.messages import TICK_RATE_HZ
from microvib.proto.states import AT_REST, ENDED, Seq

BUTTON_STATES: dict[str, frozenset[Seq]] = {
    "load": AT_REST,
    "identify": AT_REST,
    "start": frozenset({Seq.READY, Seq.DONE}),
    "stop": frozenset({Seq.RAMP_UP, Seq.RUNNING}),
    "abort": frozenset({Seq.IDENTIFYING, Seq.RAMP_UP, Seq.RUNNING, Seq.RAMP_DOWN}),
    "reset": ENDED,
    "estop": frozenset(Seq) - {Seq.FAULT, Seq.JOGGING},
}
"""Sequencer states in which each run-control command applies (the controller's table)."""


def enabled_buttons(state: str | None, controller_alive: bool) -> dict[str, bool]:
    """Which buttons the page enables: none while the controller is absent."""
    return {name: bool(controller_alive and state in states)
            for name, states in BUTTON_STATES.items()}


class StreamRing:
    """The last `capacity` samples of the decimated accel6 stream, in operator units.

    append() takes StreamMsg contents: k0 (tick of the first sample), decimation, accel
    (n, 6) SI. Messages may overlap (each carries the newest window): the overlap is
    skipped. A change of decimation, a gap or a jump back in time (a new controller epoch)
    clears the ring, so a window never spans a gap or mixes two timelines.
    """

    def __init__(self, capacity: int = 32768) -> None:
        self.capacity = capacity
        self._buf = np.zeros((capacity, 6))
        self._n = 0  # samples written in total since the last clear
        self.decimation = 0
        self.k_next = 0  # tick of the next expected sample

    def clear(self) -> None:
        self._n = 0

    def append(self, k0: int, decimation: int, accel_si: np.ndarray) -> None:
        """Add samples; overlap with what is held is skipped, a gap or a jump back clears."""
        n = accel_si.shape[0]
        end = k0 + n * decimation
        if decimation != self.decimation or end < self.k_next - decimation \
                or k0 > self.k_next:
            self.clear()
            self.decimation = decimation
        elif self._n and end <= self.k_next:
            return  # nothing new
        skip = max(0, (self.k_next - k0) // decimation) if self._n else 0
        data = accel_si[skip:][-self.capacity:] / SCALE_SI
        m = data.shape[0]
        if m == 0:
            return
        idx = (self._n + np.arange(m)) % self.capacity
        self._buf[idx] = data
        self._n += m
        self.k_next = end

    @property
    def size(self) -> int:
        return min(self._n, self.capacity)

    @property
    def rate_hz(self) -> float:
        return TICK_RATE_HZ / self.decimation if self.decimation else 0.0

    def window(self, duration_s: float) -> tuple[float, np.ndarray]:
        """The newest `duration_s` of samples (m, 6) in time order and the emulated time
        (s) of the first of them."""
        if not self.decimation or self.size == 0:
            return 0.0, np.zeros((0, 6))
        m = min(self.size, max(2, math.ceil(duration_s * self.rate_hz)))
        idx = (self._n - m + np.arange(m)) % self.capacity
        t0 = (self.k_next - m * self.decimation) / TICK_RATE_HZ
        return t0, self._buf[idx]


class DwellView:
    """The steady state of the last test, read from its recording: accel_si (n, 6) SI at
    fs_hz from t0_s (emulated s), and its amplitude spectrum (bin spacing df_hz, SI)."""

    def __init__(self, run_uid: str, t0_s: float, fs_hz: float, accel_si: np.ndarray,
                 df_hz: float, spectrum_si: np.ndarray) -> None:
        self.run_uid = run_uid
        self.t0_s, self.fs_hz = t0_s, fs_hz
        self.y = np.asarray(accel_si, dtype=float) / SCALE_SI
        self.df_hz, self.spectrum_si = df_hz, spectrum_si

    @property
    def size(self) -> int:
        return self.y.shape[0]

    @property
    def rate_hz(self) -> float:
        return self.fs_hz

    def window(self, duration_s: float) -> tuple[float, np.ndarray]:
        """The last duration_s of the dwell (operator units) and the time of its start."""
        m = min(self.size, max(2, math.ceil(duration_s * self.fs_hz)))
        return self.t0_s + (self.size - m) / self.fs_hz, self.y[self.size - m:]


def envelope(y: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Reduce y (n, c) to at most max_points rows keeping each bucket's min and max in time
    order (a sinusoid keeps its peaks). Returns (sample indices (m,), values (m, c)).

    The extremes are those of the column that varies most in the bucket; buckets hold
    ceil(n / (max_points // 2)) samples (the last one may be shorter)."""
    n = y.shape[0]
    if n <= max_points:
        return np.arange(n), y
    size = math.ceil(n / max(1, max_points // 2))
    pad = (-n) % size
    yp = np.concatenate([y, np.repeat(y[-1:], pad, axis=0)]) if pad else y
    blocks = yp.reshape(-1, size, y.shape[1])  # (buckets, size, c)
    col = np.argmax(np.ptp(blocks, axis=1), axis=1)  # (buckets,)
    sel = np.take_along_axis(blocks, col[:, None, None], axis=2)[:, :, 0]  # (buckets, size)
    base = np.arange(blocks.shape[0]) * size
    lo, hi = base + np.argmin(sel, axis=1), base + np.argmax(sel, axis=1)
    idx = np.unique(np.minimum(np.concatenate([lo, hi]), n - 1))
    return idx, y[idx]


def reduce_spectrum(df_hz: float, amp_si: np.ndarray, f_max_hz: float, max_points: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Spectrum (n_bins, 6) SI -> (freqs (m,), operator units (m, 6)) up to f_max_hz, with
    bins merged by their maximum so a line keeps its peak."""
    n_keep = min(amp_si.shape[0], int(f_max_hz / df_hz) + 1) if df_hz > 0 else 0
    amp = amp_si[:n_keep] / SCALE_SI
    freqs = np.arange(n_keep) * df_hz
    if n_keep <= max_points:
        return freqs, amp
    step = math.ceil(n_keep / max_points)
    m = n_keep // step
    blocks = amp[: m * step].reshape(m, step, 6)
    best = np.argmax(blocks.max(axis=2), axis=1)
    return freqs[np.arange(m) * step + best], blocks.max(axis=1)


def auto_window_s(freqs_hz: list[float], periods: float = 5.0, lo_s: float = 0.02,
                  hi_s: float = 2.0) -> float:
    """A time window showing `periods` periods of the lowest line, within [lo_s, hi_s]."""
    if not freqs_hz:
        return 0.2
    return float(min(hi_s, max(lo_s, periods / min(freqs_hz))))
