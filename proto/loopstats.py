"""Statistics of a block loop paced by its input: the plant's drive handler and the DAQ's
sensor handler (the PLC task, paced by its own deadlines, has TaskStats). In TaskInfo's
terms, so that the three loops read alike in status messages, the UI and the bench:

- execution: wall time spent in the handler per block (last, max, and max this run);
- exceeds: blocks whose handling took longer than the block's own duration (n_ticks / fs),
  the loop falling behind the ticks it serves;
- lateness (realtime blocks only): when a block arrived against when it was due. Clocks of
  two processes are not compared: a block's offset is its arrival time minus k0 / fs, and
  the earliest offset of the controller session is the block path's fastest transit; a
  block's lateness is its offset minus that. A controller that slipped its deadlines
  (realtime_slip_ms) moves every later offset: a block more than `slip_s` late re-anchors
  (counted as a slip), and the minimum returns as soon as a block is on time again.

Percentiles are over the last `window` blocks, computed only when asked (status rate).
Pure: the caller passes the times (perf_counter s).
"""

from __future__ import annotations

import numpy as np

from microvib.proto.messages import TICK_RATE_HZ, TaskInfo


class BlockLoopStats:
    """One handler's statistics (module docstring). Not thread-safe: call under the
    handler's lock."""

    def __init__(self, window: int = 8192, slip_s: float = 0.02) -> None:
        self.slip_s = slip_s
        self.cycle_count = self.exceed_count = self.slip_count = 0
        self.last_exec_us = self.max_exec_us = self.max_exec_run_us = 0.0
        self.lateness_max_us = 0.0
        self._late = np.zeros(window)
        self._n = 0
        self._anchor_s: float | None = None
        self._session: int | None = None

    def record(self, k0: int, n_ticks: int, arrival_s: float, exec_s: float,
               realtime: bool, session: int = 0) -> None:
        """One block of ticks [k0, k0 + n_ticks) that arrived at arrival_s and took exec_s
        to handle; lateness only for realtime blocks (fast blocks have no due time)."""
        self.cycle_count += 1
        exec_us = exec_s * 1e6
        self.last_exec_us = exec_us
        self.max_exec_us = max(self.max_exec_us, exec_us)
        self.max_exec_run_us = max(self.max_exec_run_us, exec_us)
        if exec_s > n_ticks / TICK_RATE_HZ:
            self.exceed_count += 1
        if not realtime:
            return
        offset = arrival_s - k0 / TICK_RATE_HZ
        if session != self._session or self._anchor_s is None:
            self._session, self._anchor_s = session, offset  # another controller's clock
        late_s = offset - self._anchor_s
        if late_s < 0.0:
            self._anchor_s, late_s = offset, 0.0  # the fastest transit so far
        late_us = late_s * 1e6
        self._late[self._n % self._late.size] = late_us
        self._n += 1
        self.lateness_max_us = max(self.lateness_max_us, late_us)
        if late_s > self.slip_s:
            self.slip_count += 1
            self._anchor_s = offset  # the controller moved its deadlines on

    def run_started(self) -> None:
        self.max_exec_run_us = 0.0

    def info(self) -> TaskInfo:
        n = min(self._n, self._late.size)
        p50, p99 = (np.percentile(self._late[:n], [50, 99]) if n else (0.0, 0.0))
        return TaskInfo(cycle_count=self.cycle_count, last_exec_us=self.last_exec_us,
                        max_exec_us=self.max_exec_us, exceed_count=self.exceed_count,
                        lateness_p50_us=float(p50), lateness_p99_us=float(p99),
                        lateness_max_us=self.lateness_max_us, slip_count=self.slip_count,
                        max_exec_run_us=self.max_exec_run_us)
