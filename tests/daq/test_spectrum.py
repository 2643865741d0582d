"""Amplitude-correct spectra, the ring buffer and decimation."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from microvib.daq.core.ring import TickRing, decimate
from microvib.daq.core.spectrum import AmplitudeSpectrum
from microvib.daq.core.ticks import TickTracker

FS = 5000


@pytest.mark.parametrize("offset_bins", [0.0, 0.25, 0.5])
def test_flattop_reads_the_amplitude_between_bins(offset_bins: float) -> None:
    sp = AmplitudeSpectrum(4096, FS, "flattop")
    f = (300 + offset_bins) * sp.df_hz
    t = np.arange(4096) / FS
    x = np.stack([0.7 * np.cos(2 * np.pi * f * t + 0.3), np.zeros(4096)], axis=1)
    amp = sp.compute(x)
    assert amp.shape == (2049, 2)
    assert amp[:, 0].max() == pytest.approx(0.7, rel=2e-3)
    assert amp[:, 1].max() == 0


def test_hann_on_bin_and_dc_scaling() -> None:
    sp = AmplitudeSpectrum(1000, FS, "hann")
    t = np.arange(1000) / FS
    x = (0.2 + 1.5 * np.sin(2 * np.pi * 50 * sp.df_hz * t))[:, None]
    amp = sp.compute(x)
    assert_allclose([amp[0, 0], amp[50, 0]], [0.2, 1.5], rtol=1e-9)


def test_ring_keeps_latest_contiguous_ticks_across_wrap() -> None:
    ring = TickRing(1000, width=2)
    for b in range(10):
        k0 = b * 250
        ring.push(k0, np.stack([np.arange(k0, k0 + 250), -np.arange(k0, k0 + 250)], 1))
    assert ring.available() == 1000 and ring.k_end == 2500
    k_start, x = ring.latest(700)
    assert k_start == 1800
    assert_allclose(x[:, 0], np.arange(1800, 2500))


def test_ring_restarts_on_a_gap() -> None:
    ring = TickRing(1000, width=1)
    ring.push(0, np.zeros((250, 1)))
    ring.push(500, np.ones((250, 1)))
    assert ring.available() == 250
    with pytest.raises(ValueError):
        ring.latest(300)


def test_decimation_aligns_to_multiples_of_the_factor() -> None:
    k, x = decimate(np.arange(20)[:, None], 13, 5)
    assert k == 15 and list(x[:, 0]) == [2, 7, 12, 17]


def test_tick_tracker_gaps_overlaps_duplicates() -> None:
    tr = TickTracker()
    assert tr.admit(0, 250).skip == 0
    a = tr.admit(500, 250)
    assert a.gap == (250, 500) and tr.gap_ticks == 250
    assert tr.admit(700, 250).skip == 50  # overlap: 700..750 already taken
    assert tr.admit(700, 250).skip == 250  # a duplicate is dropped entirely
    assert tr.next_k == 950 and tr.gaps == 1 and tr.dropped_ticks == 300
