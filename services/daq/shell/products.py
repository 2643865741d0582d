"""The UI products built from the latest accel6 ticks: lines, spectrum, decimated stream.

Each builder takes a snapshot (k_start, x (n, 6)) copied out of the ring under the
service's lock and returns a message (or None when there is not enough data yet), so the
computing happens outside the lock.
"""

from __future__ import annotations

import numpy as np

from microvib.daq.core.lines import LinePlan, estimate_lines
from microvib.daq.core.ring import TickRing, decimate
from microvib.daq.core.spectrum import AmplitudeSpectrum
from microvib.daq.shell.settings import DaqSettings
from microvib.proto import estimation as est
from microvib.proto import messages as m


class Products:
    """Builders configured once from the settings."""

    def __init__(self, settings: DaqSettings) -> None:
        fs = m.TICK_RATE_HZ
        self.settings = settings
        self.spectrum = AmplitudeSpectrum(settings.spectrum_n_fft, fs,
                                          settings.spectrum_window)
        self.stream_ticks = max(settings.stream_decimation,
                                round(settings.stream_window_s * fs))
        self.plan: LinePlan | None = None

    def set_lines(self, freqs_hz: list[float] | tuple[float, ...]) -> None:
        s = self.settings
        self.plan = LinePlan(freqs_hz, m.TICK_RATE_HZ, s.lines_window_s, s.lines_taper,
                             s.lines_harmonics) if freqs_hz else None

    def snapshot_ticks(self) -> int:
        """How many of the newest ticks the builders need at most."""
        need = max(self.spectrum.n_fft, self.stream_ticks)
        if self.plan is not None:
            need = max(need, self.plan.needed_ticks)
        return need

    @staticmethod
    def snapshot(ring: TickRing, n_max: int) -> tuple[int, np.ndarray] | None:
        n = min(ring.available(), n_max)
        return ring.latest(n) if n > 0 else None

    def lines(self, k_start: int, x: np.ndarray, budget: est.CalibrationBudget | None = None
              ) -> m.LinesMsg | None:
        """budget: the calibration budget of the current reduction (or None)."""
        if self.plan is None:
            return None
        k_end = k_start + x.shape[0]
        res = estimate_lines(self.plan, x, k_end, budget)
        if not res:
            return None
        return m.LinesMsg(k_end=k_end, window_ticks=max(r.n_ticks for r in res),
                          lines=[m.LineEstimate(freq_hz=r.freq_hz,
                                                amplitude=r.amplitude.tolist(),
                                                phase_rad=r.phase_rad.tolist(),
                                                n_periods=r.n_periods,
                                                uncertainty=r.uncertainty.tolist())
                                 for r in res])

    def spectrum_msg(self, k_start: int, x: np.ndarray) -> m.SpectrumMsg | None:
        n = self.spectrum.n_fft
        if x.shape[0] < n:
            return None
        amp = self.spectrum.compute(x[x.shape[0] - n:])
        return m.SpectrumMsg.of(k_end=k_start + x.shape[0], df_hz=self.spectrum.df_hz,
                                window=self.spectrum.window_name, amplitude=amp)

    def stream(self, k_start: int, x: np.ndarray) -> m.StreamMsg | None:
        n = min(x.shape[0], self.stream_ticks)
        if n < self.settings.stream_decimation:
            return None
        k0, y = decimate(x[x.shape[0] - n:], k_start + x.shape[0] - n,
                         self.settings.stream_decimation)
        return m.StreamMsg.of(k0=k0, decimation=self.settings.stream_decimation, accel=y)
