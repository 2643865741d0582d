"""Channel health: dead (flat), saturated (clipped) and non-finite channels, tick by tick.

Criteria, evaluated per tick k inside each block (one compiled pass over (B, C) volts):
- non-finite: NaN or inf at k -> fault at k (immediately).
- clipped: |v| >= clip_fraction * range_v for clip_ticks consecutive ticks -> fault.
- flat: the value has stayed within +/- tol of the value where the current run began for
  flat_ticks consecutive ticks (tol = max(flat_lsb ADC steps, flat_min_v)), while at least
  one other channel is live at k. The peer condition keeps a platform at rest with noise
  switched off (every channel flat) from being declared dead; a real sensor always shows
  noise. With the defaults (400 ticks) a dead channel is detected 80 ms after it dies.
A fault is latched: the channel stays excluded until it has shown life (finite, not
clipped, not flat) for recover_ticks consecutive ticks. Everything depends only on the data,
so the same sensor bytes always give the same exclusions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
from microvib.daq.core.channels import ChannelTable
from numba import njit
from pydantic import BaseModel, ConfigDict, Field

FAULT_OK, FAULT_FLAT, FAULT_CLIPPED, FAULT_NONFINITE = 0, 1, 2, 3
CAUSES = ("ok", "flat", "clipped", "non-finite")
_RESTORED = -1


class HealthSettings(BaseModel):
    """Detection thresholds (ticks are emulated ticks of 200 us)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    flat_ticks: Annotated[int, Field(ge=10, le=5000)] = 400
    flat_lsb: Annotated[float, Field(ge=0, le=1e6)] = 0.5
    flat_min_v: Annotated[float, Field(ge=0, le=1.0)] = 0.0
    clip_fraction: Annotated[float, Field(gt=0.5, le=1.0)] = 0.999
    clip_ticks: Annotated[int, Field(ge=1, le=5000)] = 1
    recover_ticks: Annotated[int, Field(ge=1, le=10_000_000)] = 5000


@dataclass(frozen=True)
class HealthChange:
    """A channel became faulty (kind "fault", with its cause) or healthy again ("restored")
    at tick k."""

    channel: int
    k: int
    kind: str
    cause: str


class ChannelHealth:
    """Per-channel detector state; `scan` one block at a time, in tick order."""

    def __init__(self, table: ChannelTable, settings: HealthSettings) -> None:
        c = table.n_channels
        self.settings = settings
        self._tol = np.maximum(settings.flat_lsb * table.lsb_v, settings.flat_min_v)
        self._clip_v = settings.clip_fraction * table.range_v
        self._ref = np.full(c, np.nan)
        self._flat_run = np.zeros(c, np.int64)
        self._clip_run = np.zeros(c, np.int64)
        self._alive_run = np.zeros(c, np.int64)
        self._fault = np.zeros(c, np.int64)
        self._nonfinite = np.zeros(c, np.bool_)
        self._ev_tick = np.full(c, -1, np.int64)
        self._ev_code = np.zeros(c, np.int64)

    @property
    def fault(self) -> np.ndarray:
        """(C,) current fault code per channel (0 = healthy); read-only view."""
        v = self._fault.view()
        v.flags.writeable = False
        return v

    def excluded(self) -> tuple[int, ...]:
        return tuple(int(i) for i in np.flatnonzero(self._fault))

    def scan(self, k0: int, volts: np.ndarray) -> tuple[HealthChange, ...]:
        """Update with volts (B, C) for ticks [k0, k0 + B); return the changes, in order."""
        s = self.settings
        n = _scan(volts, k0, self._tol, self._clip_v, s.flat_ticks, s.clip_ticks,
                  s.recover_ticks, self._ref, self._flat_run, self._clip_run,
                  self._alive_run, self._fault, self._nonfinite, self._ev_tick, self._ev_code)
        if n == 0:
            return ()
        idx = np.flatnonzero(self._ev_tick >= 0)
        changes = [HealthChange(int(c), int(self._ev_tick[c]),
                                "restored" if self._ev_code[c] == _RESTORED else "fault",
                                "ok" if self._ev_code[c] == _RESTORED
                                else CAUSES[self._ev_code[c]]) for c in idx]
        changes.sort(key=lambda h: (h.k, h.channel))
        return tuple(changes)


@njit(cache=True, nogil=True)
def _scan(volts, k0, tol, clip_v, flat_ticks, clip_ticks, recover_ticks,
          ref, flat_run, clip_run, alive_run, fault, nonfinite, ev_tick, ev_code) -> int:
    n_t, n_c = volts.shape
    ev_tick[:] = -1
    n_events = 0
    for t in range(n_t):
        n_live = 0
        for c in range(n_c):
            v = volts[t, c]
            if not np.isfinite(v):
                nonfinite[c] = True
                continue
            nonfinite[c] = False
            if abs(v - ref[c]) > tol[c] or not np.isfinite(ref[c]):
                ref[c] = v
                flat_run[c] = 0
            else:
                flat_run[c] += 1
            clip_run[c] = clip_run[c] + 1 if abs(v) >= clip_v[c] else 0
            if flat_run[c] < flat_ticks:
                n_live += 1
        for c in range(n_c):
            code = 0
            if nonfinite[c]:
                code = 3
            elif clip_run[c] >= clip_ticks:
                code = 2
            elif flat_run[c] >= flat_ticks and n_live > 0:
                code = 1
            if code != 0:
                alive_run[c] = 0
                if fault[c] == 0:
                    fault[c] = code
                    ev_tick[c] = k0 + t
                    ev_code[c] = code
                    n_events += 1
                continue
            alive = clip_run[c] == 0 and flat_run[c] < flat_ticks
            alive_run[c] = alive_run[c] + 1 if alive else 0
            if fault[c] != 0 and ev_tick[c] < 0 and alive_run[c] >= recover_ticks:
                fault[c] = 0
                ev_tick[c] = k0 + t
                ev_code[c] = -1
                n_events += 1
    return n_events
