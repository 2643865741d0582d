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

One definition of these rules serves every plant: the driver kit's (microvib.driver.rules,
pure as this core), which the simulated plant uses too.
"""

from __future__ import annotations

from microvib.driver.rules import Action, Decision, SafeLatch, TickKeeper

__all__ = ["Action", "Decision", "SafeLatch", "TickKeeper"]
