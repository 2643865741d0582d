"""Sensor block -> accel6 block: health scan, exclusion, reduction. Pure and allocation-light.

Per block: (1) scan the block's channels (faults found in the block exclude the channel
for the WHOLE block, so a NaN never leaks into accel6); (2) if the exclusion set changed,
switch to the reduction for the new set (cached per set); (3) reduce with one compiled
pass into a preallocated buffer. When the healthy channels no longer span six DOF the
block goes out with valid=False and zeros (the controller aborts: "measurement invalid").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from microvib.daq.core.channels import ChannelTable
from microvib.daq.core.health import ChannelHealth, HealthChange, HealthSettings
from microvib.daq.core.reduction import (
    Reduction,
    build_reduction,
    prediction_matrix,
    reduce_block,
    require_span,
)
from microvib.proto import messages as m


@dataclass(frozen=True)
class BlockReport:
    """What happened in one block. changes: health changes (in tick order);
    switched: the reduction changed in this block (new exclusion set)."""

    valid: bool
    cond: float
    excluded: tuple[int, ...]
    changes: tuple[HealthChange, ...] = ()
    switched: bool = False


class Accel6Pipeline:
    """Holds the health state and the current reduction; `process` one block at a time.

    Raises SpanError at construction when the full channel set cannot span six DOF.
    """

    def __init__(self, table: ChannelTable, health: HealthSettings | None = None,
                 cond_max: float = 1e6, max_block_ticks: int = 5000) -> None:
        self.table = table
        self.cond_max = cond_max
        self.health = ChannelHealth(table, health or HealthSettings())
        self._cache: dict[tuple[int, ...], Reduction] = {}
        self._pred: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}
        self.reduction = require_span(self._reduction(()), table)
        self._set_health_peers(())
        self._out = np.zeros((max_block_ticks, 6))
        self._steady = BlockReport(True, self.reduction.cond, ())

    def _reduction(self, excluded: tuple[int, ...]) -> Reduction:
        red = self._cache.get(excluded)
        if red is None:
            red = build_reduction(self.table, excluded, self.cond_max)
            self._cache[excluded] = red
        return red

    def _set_health_peers(self, excluded: tuple[int, ...]) -> None:
        red = self.reduction
        pred = self._pred.get(excluded)
        if pred is None:
            pred = prediction_matrix(self.table, red.active, self.cond_max)
            self._pred[excluded] = pred
        self.health.set_active(red.active, *pred)
        self.health.reset_predictions()

    @property
    def valid(self) -> bool:
        return self.reduction.spans

    def process(self, k0: int, volts: np.ndarray) -> tuple[np.ndarray, BlockReport]:
        """volts (B, C) V for ticks [k0, k0 + B) -> (accel (B, 6) SI, report).

        The returned array is a view of an internal buffer, valid until the next call.
        """
        n_t = volts.shape[0]
        if n_t > self._out.shape[0]:
            self._out = np.zeros((n_t, 6))
        out = self._out[:n_t]
        changes = self.health.scan(k0, volts)
        switched = False
        if changes:
            excluded = self.health.excluded()
            if excluded != self.reduction.excluded:
                self.reduction = self._reduction(excluded)
                self._set_health_peers(excluded)
                switched = True
                self._steady = BlockReport(self.reduction.spans, self.reduction.cond,
                                           excluded)
        red = self.reduction
        if red.spans:
            reduce_block(volts, red.active, red.matrix_v, out)
        else:
            out[:] = 0.0
        if changes:
            return out, BlockReport(red.spans, red.cond, red.excluded, changes, switched)
        return out, self._steady


def warm_up() -> None:
    """Compile (or load from numba's cache) the block kernels before the process takes its
    real-time priority: a compile at SCHED_FIFO holds a core for seconds, and with the other
    processes' start-up work can exhaust the real-time budget (`sched_rt_runtime_us`): the
    kernel then stalls every real-time task for the rest of the second. Numba compiles per
    argument type, so a synthetic table (four triaxial sensors) stands in for the plant's;
    volts come read-only (as a message gives them) or writable."""
    corners = [(0.1, 0.1), (-0.1, 0.1), (-0.1, -0.1), (0.1, -0.1)]
    axes = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    table = ChannelTable.from_channels([
        m.ChannelInfo(name=f"w{i}{j}", position_m=[x, y, 0.0], direction=d,
                      sensitivity_v_per_m_s2=0.1, range_v=10.0, bits=24,
                      noise_density_m_s2_rthz=5e-6)
        for i, (x, y) in enumerate(corners) for j, d in enumerate(axes)])
    read_only = np.zeros((2, table.n_channels))
    read_only.flags.writeable = False
    for volts in (read_only, np.zeros((2, table.n_channels))):
        Accel6Pipeline(table).process(0, volts)
