"""Timing policies of the controller's task, kept apart from the loop body.

- `fast`: no wall clock at all. Block n is released as soon as the feedback of block n - W
  has been consumed (a credit window of W blocks in flight), so the pipeline stays full and
  the run is deterministic. While the PLC is idle the clock is held: emulated time stands
  still until a command gives the task something to do.
- `realtime`: block n is released at the absolute deadline t0 + n * B * dt (sleep, then
  spin: `time.sleep` overshoots by 30-80 us here). Lateness (release time minus deadline)
  and execution time are measured TwinCAT-style; a block that finishes after the next
  block's deadline is an overrun (the exceed counter). Small lateness is caught up (the
  deadlines never drift); a stall longer than `slip_s` is not: the blocks it missed are
  not sent in a burst (their feedback would come back too late for the PLC's 100 ms
  watchdog), the deadlines move on by the stall instead and emulated time falls behind the
  wall clock by that much (counted as slips, in the task statistics).
- `step`: an external caller grants ticks (StepTicks); the task runs them and replies.
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np

from microvib.proto import messages as m
from microvib.proto import realtime as rt

Pace = Literal["fast", "realtime", "step"]

class TaskStats:
    """Cycle count, last/max execution time, exceed counter and lateness percentiles.

    Lateness and execution samples (us) go into preallocated rings; percentiles are over
    the last `window` blocks and computed only when asked (off the per-block path).
    """

    def __init__(self, window: int = 8192) -> None:
        self.cycle_count = 0
        self.exceed_count = 0
        self.last_exec_us = 0.0
        self.max_exec_us = 0.0
        self.max_exec_run_us = 0.0  # since run_started()
        self.lateness_max_us = 0.0
        self.slip_count = 0
        self.slipped_s = 0.0
        self._late = np.zeros(window)
        self._n = 0

    def record(self, lateness_us: float, exec_us: float, overrun: bool) -> None:
        self.cycle_count += 1
        self.last_exec_us = exec_us
        self.max_exec_us = max(self.max_exec_us, exec_us)
        self.max_exec_run_us = max(self.max_exec_run_us, exec_us)
        self.lateness_max_us = max(self.lateness_max_us, lateness_us)
        self._late[self._n % self._late.size] = lateness_us
        self._n += 1
        if overrun:
            self.exceed_count += 1

    def run_started(self) -> None:
        """A run began: its own max exec starts from zero (start-up stays in max_exec_us)."""
        self.max_exec_run_us = 0.0

    def lateness_percentiles(self) -> tuple[float, float]:
        n = min(self._n, self._late.size)
        if n == 0:
            return 0.0, 0.0
        p50, p99 = np.percentile(self._late[:n], [50, 99])
        return float(p50), float(p99)

    def info(self) -> m.TaskInfo:
        p50, p99 = self.lateness_percentiles()
        return m.TaskInfo(cycle_count=self.cycle_count, last_exec_us=self.last_exec_us,
                          max_exec_us=self.max_exec_us, exceed_count=self.exceed_count,
                          lateness_p50_us=p50, lateness_p99_us=p99,
                          lateness_max_us=self.lateness_max_us, slip_count=self.slip_count,
                          slipped_ms=self.slipped_s * 1e3,
                          max_exec_run_us=self.max_exec_run_us)


class RealtimeClock:
    """Absolute deadlines t0 + n * period_s for block n, never drifting with lateness."""

    def __init__(self, period_s: float, stats: TaskStats, slip_s: float = 0.02) -> None:
        self.period_s = period_s
        self.stats = stats
        self.slip_s = slip_s
        self.t0 = time.perf_counter()
        self.n0 = 0
        self._due = self.t0  # block n's deadline before any slip (for its lateness)
        self._sleeper = rt.DeadlineSleeper()

    def restart(self, n: int) -> None:
        """Re-anchor the deadlines at block n (after a hold or a long stall)."""
        self.t0 = time.perf_counter()
        self.n0 = n

    def deadline(self, n: int) -> float:
        return self.t0 + (n - self.n0) * self.period_s

    def release(self, n: int) -> float:
        """Wait for block n's deadline; returns the release time (perf_counter, s). Later
        than slip_s already: release now and move the later deadlines on (a slip)."""
        self._due = self.deadline(n)
        late_s = time.perf_counter() - self._due
        if late_s > self.slip_s:
            self.stats.slip_count += 1
            self.stats.slipped_s += late_s
            self.restart(n)
            return self.t0
        return self._sleeper.until(self._due)

    def finished(self, n: int, released_s: float) -> None:
        now = time.perf_counter()
        lateness_us = (released_s - self._due) * 1e6
        self.stats.record(lateness_us, (now - released_s) * 1e6, now > self.deadline(n + 1))
