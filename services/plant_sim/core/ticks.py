"""Tick accounting of the plant: which drive blocks to apply (pure, no clock).

The plant expects contiguous drive blocks on the controller's tick counter:
- the first block, or a block with a new `epoch` (a restarted controller): resynchronise
  the plant's tick to the block's k0 (the mechanical state carries on), then apply;
- k0 below the end of the last applied drive block: stale (late, duplicated, replayed after
  a link recovery): drop it and count it; a stale force is never applied;
- k0 at or after that end but below the plant's next tick: the plant free-ran past k0 while
  the master paused (its ticks were provisional): the master's clock wins, the plant's tick
  label moves back to k0 ("rewind") and the block is applied; except a block paced in real
  time that arrives after the watchdog tripped (`late_is_stale`): it was held up on the way
  (a link that came back), its ticks are over, and applying it would re-energise the legs
  with an old command, so it is stale too;
- k0 above the next tick (blocks lost, or the controller ran ahead of a free-running plant):
  first integrate the missing ticks on the held command (not fresh, so the watchdog counts
  them) and publish them as free-running, then apply; a gap longer than `max_gap_ticks`
  is jumped instead (the tick label moves, nothing is integrated).
"""

from __future__ import annotations

from typing import Literal, NamedTuple

Action = Literal["apply", "stale", "resync", "rewind", "gap", "jump"]


class Decision(NamedTuple):
    """What to do with one drive block; `fill_ticks` ticks to free-run first (gap)."""

    action: Action
    fill_ticks: int = 0


class TickKeeper:
    """The plant's view of the controller's clock (see the module docstring)."""

    def __init__(self, max_gap_ticks: int = 50_000) -> None:
        self.max_gap_ticks = max_gap_ticks
        self.epoch: int | None = None
        self.k_next = 0
        self.k_drive = 0  # the tick after the last applied drive block
        self.stale = 0
        self.resyncs = 0
        self.gaps = 0

    def on_drive(self, epoch: int, k0: int, late_is_stale: bool = False) -> Decision:
        """Classify a drive block; on resync or jump `k_next` already moved to k0.

        late_is_stale: a block below the next tick is stale rather than a rewind (a realtime
        block after a watchdog trip, see the module docstring)."""
        if self.epoch is None or epoch != self.epoch:
            self.epoch = epoch
            self.k_next = k0
            self.resyncs += 1
            return Decision("resync")
        if k0 < self.k_drive or (late_is_stale and k0 < self.k_next):
            self.stale += 1
            return Decision("stale")
        if k0 < self.k_next:
            self.k_next = k0
            self.resyncs += 1
            return Decision("rewind")
        if k0 > self.k_next:
            gap = k0 - self.k_next
            self.gaps += 1
            if gap > self.max_gap_ticks:
                self.k_next = k0
                return Decision("jump")
            return Decision("gap", gap)
        return Decision("apply")

    def advanced(self, n_ticks: int, fresh: bool) -> None:
        """n_ticks were integrated from k_next on: a drive block (fresh) or free-run."""
        self.k_next += n_ticks
        if fresh:
            self.k_drive = self.k_next
