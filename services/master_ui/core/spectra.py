"""Amplitude-correct spectra and plot windows of recorded accel6 (pure numpy/scipy)."""

from __future__ import annotations

import numpy as np
from scipy.signal import windows


def amplitude_spectrum(x: np.ndarray, fs_hz: float, window: str = "flattop"
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Peak-amplitude spectrum of x (n, c): (freqs (n//2+1,) Hz, amplitude (n//2+1, c)),
    same units as x. A sinusoid of amplitude a reads a at its bin (flattop: within 0.1 %)."""
    n = x.shape[0]
    w = windows.flattop(n, sym=False) if window == "flattop" else np.hanning(n)
    spec = np.fft.rfft((x - x.mean(axis=0)) * w[:, None], axis=0)
    amp = 2.0 * np.abs(spec) / w.sum()
    return np.fft.rfftfreq(n, 1.0 / fs_hz), amp


def steady_segment(n_samples: int, fs_hz: float, end_index: int | None, dwell_s: float
                   ) -> slice:
    """The slice of a record holding the dwell: `dwell_s` ending at end_index (default: the
    record's end), clipped to the record."""
    end = n_samples if end_index is None else int(min(max(end_index, 1), n_samples))
    start = max(0, end - round(dwell_s * fs_hz))
    return slice(start, end)


def plot_window(segment: slice, fs_hz: float, freqs_hz: list[float], periods: float = 5.0,
                max_s: float = 1.0) -> slice:
    """The last `periods` periods of the lowest line inside `segment` (Figures 9 and 11)."""
    length = segment.stop - segment.start
    want = min(max_s, periods / min(freqs_hz)) if freqs_hz else 0.2
    n = int(min(length, max(8, round(want * fs_hz))))
    return slice(segment.stop - n, segment.stop)
