import numpy as np
from numpy.testing import assert_allclose

from microvib.master_ui.core.live import (
    StreamRing,
    auto_window_s,
    enabled_buttons,
    envelope,
    reduce_spectrum,
)
from microvib.master_ui.core.units import SCALE_SI


def _samples(n, start=0):
    return np.outer(np.arange(start, start + n, dtype=float), np.ones(6)) * SCALE_SI


def test_ring_skips_overlap_and_keeps_time_order():
    ring = StreamRing(capacity=64)
    ring.append(0, 5, _samples(40))            # ticks 0..195
    ring.append(100, 5, _samples(40, 20))      # overlaps samples 20..39, adds 40..59
    t0, y = ring.window(10.0)
    assert ring.size == 60 and t0 == 0.0
    assert_allclose(y[:, 0], np.arange(60))


def test_ring_clears_on_gap_and_on_jump_back():
    ring = StreamRing(capacity=64)
    ring.append(0, 5, _samples(10))
    ring.append(1000, 5, _samples(4, 200))     # a gap: only the new samples remain
    assert ring.size == 4
    ring.append(0, 5, _samples(3))             # a new controller epoch
    assert ring.size == 3
    ring.append(15, 10, _samples(2))           # another decimation
    assert ring.size == 2 and ring.rate_hz == 500.0


def test_ring_window_wraps_around_capacity():
    ring = StreamRing(capacity=16)
    for i in range(5):
        ring.append(i * 50, 5, _samples(10, i * 10))
    t0, y = ring.window(0.01)                  # 10 samples at 1 kHz
    assert_allclose(y[:, 0], np.arange(40, 50))
    assert t0 == 40 * 5 / 5000


def test_envelope_keeps_the_peaks_of_a_sine():
    t = np.arange(10_000) / 5000.0
    y = np.column_stack([np.sin(2 * np.pi * 50 * t)] * 6) * 3.0
    idx, yv = envelope(y, 400)
    assert len(idx) <= 400 and np.all(np.diff(idx) > 0)
    assert_allclose([yv[:, 0].max(), yv[:, 0].min()], [3.0, -3.0], atol=0.01)


def test_reduce_spectrum_keeps_a_line_peak_in_operator_units():
    amp = np.zeros((4097, 6))
    amp[1234, 2] = 3 * 9.80665e-3                # 3 mg at bin 1234
    f, a = reduce_spectrum(0.5, amp, 1000.0, 300)
    assert len(f) <= 300
    i = int(np.argmax(a[:, 2]))
    assert a[i, 2] == 3.0 and f[i] == 617.0


def test_buttons_follow_the_sequencer_and_presence():
    assert enabled_buttons("READY", True)["start"] and not enabled_buttons("READY", True)["stop"]
    running = enabled_buttons("RUNNING", True)
    assert running["stop"] and running["abort"] and not running["identify"]
    assert enabled_buttons("FAULT", True) == {**dict.fromkeys(running, False), "reset": True}
    assert not any(enabled_buttons("READY", False).values())


def test_auto_window_shows_five_periods_of_the_lowest_line():
    assert auto_window_s([20.0, 150.0, 300.0]) == 0.25
    assert auto_window_s([5.0]) == 1.0 and auto_window_s([1000.0]) == 0.02
