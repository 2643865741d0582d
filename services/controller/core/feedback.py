"""The PLC task's feedback accounting, pure: which accel6 blocks the PLC gets, in tick order,
which are stale or foreign, which ticks are missing, and how far the credit window lets
the task run ahead of its feedback. The shell (controller/shell/task.py) keeps the queue
and the waiting; the decisions are here, unit-tested without a transport.

A feedback block is, given the next tick whose feedback the PLC has not had (`next_k`) and
the ticks driven so far (`driven_k`):
- stale: it starts before next_k (a duplicate, or one that came after its ticks were
  marked missing);
- foreign: it covers ticks not driven yet (a free-running plant's own clock: taken, it
  would mark every block up to it missing; left at the head, it would hold back the
  feedback behind it);
- later: it starts at or after the tick the task has asked for (fast and step pacing hand
  the PLC block n - W's feedback, no later one, when it makes block n);
- used: anything else; the ticks between next_k and its k0 are missing first.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum


class Take(Enum):
    STALE = "stale"
    FOREIGN = "foreign"
    LATER = "later"
    USE = "use"


def _counters() -> dict[str, int]:
    return {"feedback_missing": 0, "feedback_stale": 0, "feedback_invalid": 0,
            "feedback_foreign": 0}


@dataclass
class FeedbackLedger:
    """Feedback accounting of one task (ticks of B per block)."""

    block_ticks: int
    next_k: int = 0  # first tick whose feedback the PLC has not had
    counters: dict[str, int] = field(default_factory=_counters)

    def sort(self, k0: int, n_ticks: int, driven_k: int, limit_k: int | None = None) -> Take:
        """What to do with the block [k0, k0 + n_ticks) at the head of the queue."""
        if k0 < self.next_k:
            self.counters["feedback_stale"] += 1
            return Take.STALE
        if k0 + n_ticks > driven_k:
            self.counters["feedback_foreign"] += 1
            return Take.FOREIGN
        if limit_k is not None and k0 >= limit_k:
            return Take.LATER
        return Take.USE

    def missing_before(self, k0: int) -> list[int]:
        """The first ticks of the blocks missing before a used block at k0 (now marked)."""
        gaps = []
        while k0 > self.next_k:
            gaps.append(self.missing())
        return gaps

    def missing(self) -> int:
        """Mark the next block missing (its feedback will not come); its first tick."""
        k0 = self.next_k
        self.counters["feedback_missing"] += 1
        self.next_k = k0 + self.block_ticks
        return k0

    def used(self, k0: int, n_ticks: int, valid: bool) -> None:
        if not valid:
            self.counters["feedback_invalid"] += 1
        self.next_k = k0 + n_ticks

    def credit_k(self, n: int, window_blocks: int, io_up: bool) -> int:
        """The tick whose feedback must be in before block n is made (fast, step pacing).

        While the I/O comes up, one block at a time: how many blocks the start-up takes
        must not depend on timing, or fast runs would not be deterministic."""
        window = window_blocks if io_up else 1
        return (n - window + 1) * self.block_ticks
