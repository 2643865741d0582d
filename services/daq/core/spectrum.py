"""Amplitude-correct windowed spectra of accel6.

Peak amplitude per bin: |X_b| * 2 / sum(w) (DC and Nyquist: |X_b| / sum(w)), i.e. the
window's coherent gain is divided out, so a sinusoid of amplitude A reads A at its bin.
With the flat-top window (default) that holds wherever the tone falls between bins
(scalloping loss < 0.02 %); with Hann it holds only for a tone on a bin (up to -15 % in
between), with a narrower main lobe. The window is periodic (DFT-even).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.signal import get_window

WindowName = Literal["flattop", "hann", "boxcar"]


class AmplitudeSpectrum:
    """n_fft-point amplitude spectrum of (n_fft, D) blocks; precomputed window."""

    def __init__(self, n_fft: int, fs: float, window: WindowName = "flattop") -> None:
        if n_fft < 8:
            raise ValueError(f"n_fft: at least 8 (got {n_fft})")
        self.n_fft = n_fft
        self.fs = fs
        self.window_name = window
        self.window = get_window(window, n_fft, fftbins=True)
        gain = float(self.window.sum())
        n_bins = n_fft // 2 + 1
        self._scale = np.full(n_bins, 2.0 / gain)
        self._scale[0] = 1.0 / gain
        if n_fft % 2 == 0:
            self._scale[-1] = 1.0 / gain
        self._buf = np.empty((n_fft, 1))

    @property
    def n_bins(self) -> int:
        return self.n_fft // 2 + 1

    @property
    def df_hz(self) -> float:
        return self.fs / self.n_fft

    def compute(self, x: np.ndarray) -> np.ndarray:
        """x (n_fft, D) -> amplitude (n_bins, D), same units as x, peak."""
        if x.shape[0] != self.n_fft:
            raise ValueError(f"spectrum: {x.shape[0]} samples, expected {self.n_fft}")
        if self._buf.shape != x.shape:
            self._buf = np.empty(x.shape)
        np.multiply(x, self.window[:, None], out=self._buf)
        spec = np.abs(np.fft.rfft(self._buf, axis=0))
        spec *= self._scale[:, None]
        return spec
