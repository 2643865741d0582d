"""Tick accounting of the plant: which drive blocks to apply (pure, no clock).

The plant expects contiguous drive blocks on the controller's tick counter:
- the first block, or a block with a higher `epoch` (a restarted controller, or one that
  brings its I/O up again): resynchronise the plant's tick to the block's k0 (the
  mechanical state carries on), then apply; a lower epoch is an old session: stale;
- k0 below the end of the last applied drive block: stale (late, duplicated, replayed after
  a link recovery): drop it and count it; a stale force is never applied;
- k0 at or after that end but below the plant's next tick: the plant free-ran past k0 while
  the master paused (its ticks were provisional): the master's clock wins, the plant's tick
  label moves back to k0 ("rewind") and the block is applied;
- after the watchdog tripped (`tripped`), a block of the same epoch was held up on the way
  (a link that came back) and applying it would re-energise the legs with an old command:
  a realtime block below the next tick is stale (its ticks are over), and so is every fast
  or step block (a controller that resumes after a loss does so with a new epoch);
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

    def on_drive(self, epoch: int, k0: int, *, tripped: bool = False,
                 realtime: bool = False) -> Decision:
        """Classify a drive block; on resync or jump `k_next` already moved to k0.

        tripped: the watchdog has tripped since the last applied block; realtime: the block
        is paced in real time (see the module docstring for both)."""
        if self.epoch is not None and epoch < self.epoch:
            self.stale += 1
            return Decision("stale")
        if self.epoch is None or epoch > self.epoch:
            self.epoch = epoch
            self.k_next = k0
            self.resyncs += 1
            return Decision("resync")
        held_up = tripped and (not realtime or k0 < self.k_next)
        if k0 < self.k_drive or held_up:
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
