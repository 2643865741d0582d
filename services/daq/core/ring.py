"""A ring buffer of the latest accel6 ticks, indexed by tick, with contiguity tracking.

Line estimates, spectra and live streams read the most recent stretch of contiguous ticks;
a gap or a jump back in k restarts the contiguous stretch, so no estimate ever spans a hole.
"""

from __future__ import annotations

import numpy as np


class TickRing:
    """capacity_ticks x width float64, slot = k mod capacity."""

    def __init__(self, capacity_ticks: int, width: int = 6) -> None:
        self.capacity = capacity_ticks
        self._data = np.zeros((capacity_ticks, width))
        self.k_end: int | None = None  # one past the newest tick
        self._k_contig = 0  # first tick of the current contiguous stretch

    def clear(self) -> None:
        self.k_end = None

    def push(self, k0: int, block: np.ndarray) -> None:
        """Store block (B, width) for ticks [k0, k0 + B)."""
        n = block.shape[0]
        if self.k_end is None or k0 != self.k_end:
            self._k_contig = k0
        if n >= self.capacity:
            block = block[n - self.capacity:]
            k0 += n - self.capacity
            n = self.capacity
        i0 = k0 % self.capacity
        first = min(n, self.capacity - i0)
        self._data[i0:i0 + first] = block[:first]
        if first < n:
            self._data[:n - first] = block[first:]
        self.k_end = k0 + n

    def available(self) -> int:
        """Contiguous ticks ending at k_end that are still held."""
        if self.k_end is None:
            return 0
        return min(self.k_end - self._k_contig, self.capacity)

    def latest(self, n: int) -> tuple[int, np.ndarray]:
        """(k_start, copy (n, width)) of the newest n contiguous ticks; n <= available()."""
        if n > self.available() or self.k_end is None:
            raise ValueError(f"ring: {n} ticks asked, {self.available()} available")
        k_start = self.k_end - n
        idx = (np.arange(k_start, self.k_end) % self.capacity)
        return k_start, self._data[idx]


def decimate(x: np.ndarray, k_start: int, factor: int) -> tuple[int, np.ndarray]:
    """Every factor-th row of x (N, D) at ticks that are multiples of factor.

    Returns (k of the first kept row, view). Picking (no filter) is right for display as
    long as fs / factor exceeds twice the band (factor 5: 1 kHz for a 300 Hz band).
    """
    first = (-k_start) % factor
    return k_start + first, x[first::factor]
