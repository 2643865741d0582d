"""Channel health: dead (flat), saturated (clipped) and non-finite channels, tick by tick.

Criteria, evaluated per tick k inside each block (one compiled pass over (B, C) volts):
- non-finite: NaN or inf at k -> fault at k (immediately).
- clipped: |v| >= clip_fraction * range_v for clip_ticks consecutive ticks -> fault.
- flat: the value has stayed within +/- tol of the value where the current run began for
  flat_ticks consecutive ticks (tol = max(flat_lsb ADC steps, flat_min_v)) WHILE THE OTHER
  CHANNELS SAY IT SHOULD HAVE MOVED: the rigid-body fit of the other active channels,
  projected on this channel's axis, has varied by at least expect = max(flat_expect_lsb ADC
  steps, flat_expect_min_v) during the run. So a channel orthogonal to the motion (z in an
  x-only test without noise) or a platform at rest is not dead, while a stuck channel on a
  moving axis is caught. When the other channels alone cannot span six DOF the check falls
  back to "flat while another channel is live" (the safe side: rather invalid than wrong).
  With the defaults (400 ticks) a dead channel is detected 80 ms after it dies.
A fault is latched: the channel stays excluded until it has shown life (finite, not
clipped, not flat) for recover_ticks consecutive ticks. Everything depends only on the data,
so the same sensor bytes always give the same exclusions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
from numba import njit
from pydantic import BaseModel, ConfigDict, Field

from microvib.daq.core.channels import ChannelTable

FAULT_OK, FAULT_FLAT, FAULT_CLIPPED, FAULT_NONFINITE = 0, 1, 2, 3
CAUSES = ("ok", "flat", "clipped", "non-finite")
_RESTORED = -1
Arr = np.ndarray  # the compiled kernels' arrays (numba types them from the call)


class HealthSettings(BaseModel):
    """Detection thresholds (ticks are emulated ticks of 200 us)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    flat_ticks: Annotated[int, Field(ge=10, le=5000)] = 400
    flat_lsb: Annotated[float, Field(ge=0, le=1e6)] = 0.5
    flat_min_v: Annotated[float, Field(ge=0, le=1.0)] = 0.0
    flat_expect_lsb: Annotated[float, Field(ge=0, le=1e9)] = 8.0
    flat_expect_min_v: Annotated[float, Field(ge=0, le=10.0)] = 1e-6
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
    """Per-channel detector state; `scan` one block at a time, in tick order.

    `set_active` gives the channels in use and the peer prediction (see
    reduction.prediction_matrix); it must be called before the first scan.
    """

    def __init__(self, table: ChannelTable, settings: HealthSettings) -> None:
        c = table.n_channels
        self.settings = settings
        self._tol = np.maximum(settings.flat_lsb * table.lsb_v, settings.flat_min_v)
        self._expect = np.maximum(settings.flat_expect_lsb * table.lsb_v,
                                  settings.flat_expect_min_v)
        self._clip_v = settings.clip_fraction * table.range_v
        self._ref = np.full(c, np.nan)
        self._flat_run = np.zeros(c, np.int64)
        self._clip_run = np.zeros(c, np.int64)
        self._alive_run = np.zeros(c, np.int64)
        self._fault = np.zeros(c, np.int64)
        self._nonfinite = np.zeros(c, np.bool_)
        self._pred_lo = np.full(c, np.inf)
        self._pred_hi = np.full(c, -np.inf)
        self._ev_tick = np.full(c, -1, np.int64)
        self._ev_code = np.zeros(c, np.int64)
        self._active = np.arange(c, dtype=np.int64)
        self._h = np.zeros((c, c))
        self._critical = np.ones(c, np.bool_)

    def set_active(self, active: np.ndarray, h: np.ndarray, critical: np.ndarray) -> None:
        """active (n,) channel indices; h (C, n) V/V; critical (C,) bool."""
        self._active = np.ascontiguousarray(active, dtype=np.int64)
        self._h = np.ascontiguousarray(h, dtype=np.float64)
        self._critical = np.ascontiguousarray(critical, dtype=np.bool_)

    def reset_predictions(self) -> None:
        """Forget the peer-prediction ranges (after the active set changed)."""
        self._pred_lo[:] = np.inf
        self._pred_hi[:] = -np.inf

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
        limits = np.array([s.flat_ticks, s.clip_ticks, s.recover_ticks], dtype=np.int64)
        n = _scan(volts, k0, limits, self._tol, self._expect, self._clip_v, self._active,
                  self._h, self._critical,
                  (self._ref, self._pred_lo, self._pred_hi),
                  (self._flat_run, self._clip_run, self._alive_run, self._fault),
                  self._nonfinite, self._ev_tick, self._ev_code)
        if n == 0:
            return ()
        idx = np.flatnonzero(self._ev_tick >= 0)
        changes = [HealthChange(int(c), int(self._ev_tick[c]),
                                "restored" if self._ev_code[c] == _RESTORED else "fault",
                                "ok" if self._ev_code[c] == _RESTORED
                                else CAUSES[self._ev_code[c]]) for c in idx]
        changes.sort(key=lambda h: (h.k, h.channel))
        return tuple(changes)


@njit(cache=True)
def _update_tick(volts: Arr, t: int, tol: Arr, clip_v: Arr, limits: Arr, ref: Arr, lo: Arr,
                 hi: Arr, flat_run: Arr, clip_run: Arr, nonfinite: Arr, fault: Arr
                 ) -> tuple[int, int]:
    """Advance every channel's runs by tick t; (live channels, channels needing a decision)."""
    flat_ticks, clip_ticks = limits[0], limits[1]
    n_live = 0
    n_attention = 0
    for c in range(volts.shape[1]):
        v = volts[t, c]
        if not np.isfinite(v):
            nonfinite[c] = True
            n_attention += 1
            continue
        nonfinite[c] = False
        if abs(v - ref[c]) > tol[c] or not np.isfinite(ref[c]):
            ref[c] = v
            flat_run[c] = 0
            lo[c] = np.inf
            hi[c] = -np.inf
        else:
            flat_run[c] += 1
        clip_run[c] = clip_run[c] + 1 if abs(v) >= clip_v[c] else 0
        if flat_run[c] < flat_ticks:
            n_live += 1
        if fault[c] != 0 or clip_run[c] >= clip_ticks or flat_run[c] >= flat_ticks:
            n_attention += 1
    return n_live, n_attention


@njit(cache=True)
def _predict_tick(volts: Arr, t: int, active: Arr, h: Arr, lo: Arr, hi: Arr, flat_run: Arr,
                  nonfinite: Arr) -> None:
    """Track the range of the peer prediction of every channel that is not moving."""
    for c in range(volts.shape[1]):
        if flat_run[c] == 0 or nonfinite[c]:
            continue
        p = 0.0
        for j in range(active.shape[0]):
            p += h[c, j] * volts[t, active[j]]
        lo[c] = min(lo[c], p)
        hi[c] = max(hi[c], p)


@njit(cache=True)
def _flat_score(c: int, n_live: int, critical: Arr, lo: Arr, hi: Arr, expect: Arr) -> float:
    """> 0 when channel c, flat for long enough, should have moved (larger = surer)."""
    if critical[c]:
        return 0.5 if n_live > 0 else 0.0
    r = (hi[c] - lo[c]) / expect[c]
    return r if r >= 1.0 else 0.0


@njit(cache=True)
def _scan(volts: Arr, k0: int, limits: Arr, tol: Arr, expect: Arr, clip_v: Arr, active: Arr,
          h: Arr, critical: Arr, state_f: tuple[Arr, Arr, Arr],
          state_i: tuple[Arr, Arr, Arr, Arr], nonfinite: Arr, ev_tick: Arr, ev_code: Arr
          ) -> int:
    flat_ticks, clip_ticks, recover_ticks = limits[0], limits[1], limits[2]
    ref, lo, hi = state_f
    flat_run, clip_run, alive_run, fault = state_i
    ev_tick[:] = -1
    n_events = 0
    flat_done = False  # one flat exclusion per block: a dead channel also distorts the
    # peer predictions of the others, so only the most inconsistent one is taken, and the
    # rest are judged again against the reduced set from the next block on
    for t in range(volts.shape[0]):
        n_live, n_attention = _update_tick(volts, t, tol, clip_v, limits, ref, lo, hi,
                                           flat_run, clip_run, nonfinite, fault)
        _predict_tick(volts, t, active, h, lo, hi, flat_run, nonfinite)
        if n_attention == 0:
            continue  # every channel healthy and moving: nothing to decide at this tick
        best, best_score = -1, 0.0
        for c in range(volts.shape[1]):
            code = 3 if nonfinite[c] else (2 if clip_run[c] >= clip_ticks else 0)
            if code == 0 and flat_run[c] >= flat_ticks and fault[c] == 0 and not flat_done:
                score = _flat_score(c, n_live, critical, lo, hi, expect)
                if score > best_score:
                    best, best_score = c, score
            if code != 0:
                alive_run[c] = 0
                if fault[c] == 0:
                    fault[c] = code
                    ev_tick[c] = k0 + t
                    ev_code[c] = code
                    n_events += 1
                continue
            if fault[c] == 0:
                continue  # alive_run only matters for excluded channels (recovery)
            alive = clip_run[c] == 0 and flat_run[c] < flat_ticks
            alive_run[c] = alive_run[c] + 1 if alive else 0
            if ev_tick[c] < 0 and alive_run[c] >= recover_ticks:
                fault[c] = 0
                ev_tick[c] = k0 + t
                ev_code[c] = -1
                n_events += 1
        if best >= 0:
            fault[best] = 1
            ev_tick[best] = k0 + t
            ev_code[best] = 1
            n_events += 1
            flat_done = True
    return n_events
