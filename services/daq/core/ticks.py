"""Tick accounting for one block stream: gaps, overlaps and duplicates, by k0.

Every tick is taken exactly once: a block that starts after the expected tick leaves a gap
(recorded), one that overlaps what was already taken has its old ticks dropped (counted).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Admit:
    """What to do with one block: keep rows [skip, n_ticks); gap = missing [k_start, k_end)
    before it, or None."""

    skip: int
    gap: tuple[int, int] | None


class TickTracker:
    """Expected next tick of a stream, and counters (gaps, gap ticks, dropped ticks)."""

    def __init__(self) -> None:
        self.next_k: int | None = None
        self.gaps = 0
        self.gap_ticks = 0
        self.dropped_ticks = 0
        self.blocks = 0

    def admit(self, k0: int, n_ticks: int) -> Admit:
        self.blocks += 1
        gap = None
        skip = 0
        if self.next_k is not None:
            if k0 > self.next_k:
                gap = (self.next_k, k0)
                self.gaps += 1
                self.gap_ticks += k0 - self.next_k
            elif k0 < self.next_k:
                skip = min(n_ticks, self.next_k - k0)
                self.dropped_ticks += skip
        end = k0 + n_ticks
        self.next_k = end if self.next_k is None else max(self.next_k, end)
        return Admit(skip, gap)
