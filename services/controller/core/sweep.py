"""The closed-loop sine sweep as an engine Source (pure core).

Timeline (ticks from the sweep's first tick): a cosine ramp up at the first frequency,
a settle there (the loop converges, no bands yet), the passes (proto.sweepspec), a tail
at the last frequency (part of the last pass: its tracking windows reach the band's
edge as the settle's do at the start), a cosine ramp down there. The frequency f[k]
follows the pass law (log: f0 (f1 / f0)^u, lin: f0 + (f1 - f0) u, u the pass's elapsed
fraction) and the phase is its running sum, phi[k + 1] = phi[k] + 2 pi f[k] / fs,
carried from block to block (kept modulo 2 pi), so frequency and phase are continuous
across passes and ramps; an abort freezes the frequency where it is and ramps the
amplitude down.

Drive, per leg: F[k] = a[k] Re(C[k] e^{j phi[k]}) with a the ramp and
C = n H^-1(f) (r(f) + s(f) c): r the reference phasors (6,) SI, H^-1 the regularised
inverse of the identified FRF at the instantaneous frequency (a table over the band,
interpolated in log f), c (6,) the loop's correction in units of s (s: the largest
reference of the kind, per axis), n <= 1 the notch factor that keeps every limit
channel within its profile (sweep_limits.py). C is computed at each block's last tick
and interpolated linearly from the previous block's, so it has no steps.

Loop (proto.sweepspec's compression): the tracking filter (tracking.py) estimates the
response A over its window; once a window has seen only the present correction (and
the half window before it), c <- c - kappa e, e = (A - n r) / (n s) shrunk by
noise_k standard uncertainties (no correction inside the noise). The window's
reference is the mean of its blocks' (a n r).

Safety on every estimate over a pass: the dB bands around n r (beyond by 5 u: as the
line tests), the cross axes (no reference) against their stated level in dB of s (an
alarm), the legs' stroke and speed from the measured motion (sweep_safety.py).
The profile keeps an estimate per 1 / points_per_octave octave of each pass
(profile.py reduces it), and the first one wholly in the tail, at the last pass's end
frequency: a pass's first point sits at its start frequency (its window reaches back
into the settle, or the pass before at a turn), the last pass's last point at its end;
an up-down sweep's up pass ends within 1 / points_per_octave octave of the turn, which
the down pass's first point covers.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from microvib.controller.core.sweep_limits import Limit, Limits, ResponseChannel
from microvib.controller.core.sweep_math import scale_of
from microvib.controller.core.sweep_points import Block, BlockRing, Cancel, Point, WindowView
from microvib.controller.core.sweep_refine import Refiner
from microvib.controller.core.sweep_safety import judge
from microvib.controller.core.tracking import Estimate, Tracker, block_stats

ESTIMATE_TICKS = 250  # 50 ms
Reference = Callable[[np.ndarray], np.ndarray]  # freqs (n,) Hz -> (n, 6) complex SI


@dataclass(frozen=True)
class SweepConfig:
    """Everything the sweep needs, SI. passes: (from Hz, to Hz) each, pass_ticks long;
    grid_hz (n,) / h_inv (n, 6, 6): the inverse FRF table; reference / force_limit (None:
    none) / response (the response limits); jacobian (6, 6); stroke_m, speed_m_s: leg
    limits; axes: indices with a reference; scale_radius_m converts between kinds for s;
    bands in dB."""

    fs: int
    passes: list[tuple[float, float]]
    pass_ticks: int
    log: bool
    ramp_ticks: int
    settle_ticks: int
    grid_hz: np.ndarray
    h_inv: np.ndarray
    reference: Reference
    force_limit: Limit | None
    jacobian: np.ndarray
    stroke_m: float
    speed_m_s: float
    axes: list[int]
    compression: float = 0.5
    noise_k: float = 2.0
    tracking_cycles: float = 6.0
    tracking_min_ticks: int = 500
    tracking_max_ticks: int = 10_000
    alarm_db: float = 1.0
    abort_db: float = 3.0
    cross_alarm_db: float = -20.0
    scale_radius_m: float = 0.15
    points_per_octave: int = 48
    max_correction: float = 1.0  # |c| per axis, in units of s (a runaway is an abort)
    tail_ticks: int = 0  # held at the last frequency after the last pass (part of it)
    response: list[ResponseChannel] = field(default_factory=list)
    refine: bool = False  # online refinement of the inverse FRF (sweep_refine.py)

    @property
    def total_ticks(self) -> int:
        return (2 * self.ramp_ticks + self.settle_ticks + len(self.passes) * self.pass_ticks
                + self.tail_ticks)


@dataclass
class Sweep:
    """The engine Source of one sweep run (see the module text)."""

    cfg: SweepConfig
    kb: int = -1
    phase: float = 0.0  # phi at tick k_synth, rad (mod 2 pi)
    k_synth: int = -1
    c: np.ndarray = field(default_factory=lambda: np.zeros(6, complex))
    version: int = 0
    updates: int = 0
    abort_cause: str = ""
    alarms: list[str] = field(default_factory=list)
    points: list[Point] = field(default_factory=list)
    fed_to: int = -1  # the last feedback tick + 1
    _c_end: np.ndarray = field(default_factory=lambda: np.zeros(6, complex))
    _blocks: deque[Block] = field(default_factory=deque)  # in flight, oldest first
    _cancel: Cancel | None = None
    alarmed: set[tuple[int, int]] = field(default_factory=set)
    _last_kept: dict[int, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.tracker = Tracker(self.cfg.tracking_max_ticks)
        self.ring = BlockRing(self.tracker.cap)  # the fed blocks' records, at its slots
        c = self.cfg
        self._log_grid = np.log(c.grid_hz)
        # the reference and the limit tabulated once on the inverse's grid (0.4 % steps
        # in the PLC): a block then costs a few interpolations, not the spec's profile
        self._ref_tab = np.asarray(c.reference(c.grid_hz), complex)
        self.limits = Limits(c.grid_hz, c.force_limit, c.response, c.noise_k)
        self.refiner = Refiner(self._log_grid, c.compression) if c.refine else None
        self._corr = np.zeros(6, complex)
        t = c.ramp_ticks + c.settle_ticks + np.arange(len(c.passes) + 1) * c.pass_ticks
        t[-1] += c.tail_ticks
        self._edges = np.concatenate([[0, c.ramp_ticks], t, [t[-1] + c.ramp_ticks]])
        self._since_estimate = 0

    # --- timeline ----------------------------------------------------------------------
    def nominal(self, k: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(f Hz, ramp a, pass index (-1 outside)) at ticks k (n,), before any cancel."""
        c = self.cfg
        t = np.asarray(k, np.int64) - self.kb
        # segments: 0 before, 1 ramp up, 2 settle, 3.. passes, then ramp down, then after
        seg = np.searchsorted(self._edges, t, side="right")
        f = np.full(t.shape, float(c.passes[0][0]))
        a = np.ones(t.shape)
        idx = np.full(t.shape, -1)
        n_pass = len(c.passes)
        for sg in np.unique(seg):
            m = seg == sg
            ts = t[m]
            if sg == 0:
                a[m] = 0.0
            elif sg == 1:
                a[m] = 0.5 - 0.5 * np.cos(np.pi * ts / c.ramp_ticks)
            elif 3 <= sg < 3 + n_pass:
                i = int(sg - 3)
                f0, f1 = c.passes[i]
                # u > 1 only in the tail after the last pass: held at its end
                u = np.minimum((ts - self._edges[sg - 1]) / c.pass_ticks, 1.0)
                f[m] = f0 * (f1 / f0) ** u if c.log else f0 + (f1 - f0) * u
                idx[m] = i
            elif sg >= 3 + n_pass:
                f[m] = c.passes[-1][1]
                td = ts - self._edges[-2]
                a[m] = np.where(td < c.ramp_ticks, 0.5 + 0.5 * np.cos(
                    np.pi * np.minimum(td, c.ramp_ticks) / c.ramp_ticks), 0.0)
        return f, a, idx

    def timeline(self, k: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As nominal, with an abort's freeze and ramp down applied."""
        f, a, idx = self.nominal(k)
        cn = self._cancel
        if cn is not None:
            after = k >= cn.k
            t = np.clip(k - cn.k, 0, cn.ticks)
            f = np.where(after, cn.f_hz, f)
            a = np.where(after, cn.a * (0.5 + 0.5 * np.cos(np.pi * t / cn.ticks)), a)
            a = np.where(k >= cn.k + cn.ticks, 0.0, a)
            idx = np.where(after, -1, idx)
        return f, a, idx

    # --- Source ------------------------------------------------------------------------
    def begin(self, k: int) -> None:
        self.kb, self.k_synth = k, k
        # the amplitude ramp starts the drive: C itself starts where it is, not from zero
        self._c_end = self.command(self.cfg.passes[0][0])[0]

    def cancel(self, k: int, ramp_ticks: int) -> None:
        if self.kb < 0 or self.idle(k):
            return
        f, a, _ = self.timeline(np.array([k]))
        end = k + max(1, ramp_ticks)
        if self._cancel is not None and self._cancel.k + self._cancel.ticks <= end:
            return  # already ramping down at least as fast
        self._cancel = Cancel(k, max(1, ramp_ticks), float(f[0]), float(a[0]))

    def idle(self, k: int) -> bool:
        if self.kb < 0:
            return False
        if self._cancel is not None:
            return k >= self._cancel.k + self._cancel.ticks
        return k >= self.kb + self.cfg.total_ticks

    def command(self, f_hz: float) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """(leg phasors C (6,) N, reference n r (6,) SI, notch n, scale s (6,) SI) at f
        with the present correction (ramp not applied)."""
        i, w = self._weights(f_hz)
        r = (1 - w) * self._ref_tab[i] + w * self._ref_tab[i + 1]
        s = scale_of(r, self.cfg.scale_radius_m)
        h_inv = (1 - w) * self.cfg.h_inv[i] + w * self.cfg.h_inv[i + 1]
        corr = self.c if self.refiner is None else self.c + self.refiner.at(i, w)
        self._corr = corr
        legs = h_inv @ (r + s * corr)
        notch = self.limits.notch(i, w, legs, r, s) if self.limits.any else 1.0
        return legs * notch, r * notch, notch, s

    def _weights(self, f_hz: float) -> tuple[int, float]:
        """(i, w): f_hz between grid nodes i and i + 1, log-linear weight w of i + 1."""
        lf, g = math.log(f_hz), self._log_grid
        i = min(max(int(np.searchsorted(g, lf)) - 1, 0), len(g) - 2)
        return i, min(max((lf - g[i]) / (g[i + 1] - g[i]), 0.0), 1.0)

    def add(self, k0: int, out: np.ndarray) -> float:
        n = out.shape[0]
        if self.kb < 0 or self.idle(k0):
            return float(np.abs(out).max()) if n else 0.0
        k = np.arange(k0, k0 + n)
        f, a, idx = self.timeline(k)
        dphi = 2 * np.pi * f / self.cfg.fs
        phi = self.phase + np.concatenate([[0.0], np.cumsum(dphi[:-1])])
        self.phase = float((phi[-1] + dphi[-1]) % (2 * np.pi))
        self.k_synth = k0 + n
        legs, ref, notch, s = self.command(float(f[-1]))
        frac = (np.arange(1, n + 1) / n)[:, None]
        c_t = self._c_end[None, :] + frac * (legs - self._c_end)[None, :]
        self._c_end = legs
        cos, sin = np.cos(phi), np.sin(phi)
        on = k >= self.kb
        force = a[:, None] * (c_t.real * cos[:, None] - c_t.imag * sin[:, None])
        out += np.where(on[:, None], force, 0.0)
        mid = int(idx[n // 2])
        am = float(a.mean())
        self._blocks.append(Block(k0, cos, sin, float(f.mean()), float(a.min()), am * ref,
                                  am * notch * s, self.version, mid, np.abs(legs) * am,
                                  notch, self._corr))
        return float(np.abs(out).max())

    def missing(self, k0: int, n_ticks: int) -> None:
        while self._blocks and self._blocks[0].k0 <= k0:
            self._blocks.popleft()
        self.tracker.reset()

    def feed(self, k0: int, accel: np.ndarray) -> None:
        q = self._blocks
        while q and q[0].k0 < k0:  # never fed: lost on the way
            q.popleft()
        if not q or q[0].k0 != k0:
            return
        rec = q.popleft()
        self.fed_to = k0 + accel.shape[0]
        seq = self.tracker.push(block_stats(k0, rec.cos, rec.sin, accel))
        self.ring.put(self.tracker.slot(seq), rec)
        # an estimate at most every ESTIMATE_TICKS: small realtime blocks would otherwise
        # solve (and judge) the same window dozens of times
        self._since_estimate += accel.shape[0]
        if self._since_estimate < ESTIMATE_TICKS:
            return
        self._since_estimate = 0
        win = self._window_ticks(rec.f_hz)
        est = self.tracker.estimate(win)
        if est is None:
            return
        self._use(est, self.ring.view(self.tracker.slots(est.first, est.end)), win)

    def _window_ticks(self, f_hz: float) -> int:
        c = self.cfg
        want = max(c.tracking_cycles / f_hz * c.fs, c.tracking_min_ticks)
        return int(min(want, c.tracking_max_ticks))

    # --- control and safety on one estimate ----------------------------------------------
    def _use(self, est: Estimate, v: WindowView, win: int) -> None:
        ref, scale, f_hz = v.ref, v.scale, v.f_hz
        full = v.a_min >= 0.999 and self._cancel is None
        # a point belongs to the pass of its newest block; its window may reach back into
        # the settle (at the first pass's start frequency) or the pass before (the same
        # frequency at a turn), so that the profile begins at the band's edge
        p = v.last_pass
        in_pass = full and p >= 0 and v.passes_ok
        if full and self.limits.any:
            self.limits.observe(est.phasor, est.u, ref, scale)
        if in_pass:
            self._keep(Point(p, est.ka, est.kb, f_hz, est.phasor, est.u, ref, scale, v.notch,
                             v.force_n, self.limits.values(est.phasor, v.force_n),
                             self.limits.at(*self._weights(f_hz))))
            self._safety(est, ref, f_hz, p)
        if full and self._fresh(est, v, win):
            self._correct(est, v)

    def _fresh(self, est: Estimate, v: WindowView, win: int) -> bool:
        """Every block of the window (and of the half window before it) was driven with
        the present correction (versions only grow: the oldest block of the two says)."""
        if v.oldest_version != self.version:
            return False
        s0 = self.tracker.first_covering(est.first, win // 2)
        return s0 is not None and int(self.ring.version[self.tracker.slot(s0)]) == self.version

    def _correct(self, est: Estimate, v: WindowView) -> None:
        ref, scale, f_hz = v.ref, v.scale, v.f_hz
        e = (est.phasor - ref) / scale
        u = est.u / scale
        mag = np.abs(e)
        shrink = np.where(mag > 0, np.maximum(0.0, 1.0 - self.cfg.noise_k * u
                                              / np.maximum(mag, 1e-300)), 0.0)
        if self.refiner is not None and not self._refine(v, float(np.max(
                mag * shrink)), float(np.max(u))):
            return  # the guard flattened the table: the next window judges it anew
        if not np.any(shrink > 0):
            return  # inside the noise: nothing to correct
        if self.refiner is not None and v.last_pass >= 0:
            p = v.last_pass
            # the table's part of the correction the window had (c: the settle's, fixed)
            used = v.corr - self.c
            self.refiner.update(p, self._up(p), math.log(f_hz), used, -e * shrink,
                                self.cfg.max_correction)
        else:
            step = -self.cfg.compression * e * shrink
            self.c = self.c + step
        big = np.abs(self.c) > self.cfg.max_correction
        self.c = np.where(big, self.c / np.maximum(np.abs(self.c), 1e-300)
                          * self.cfg.max_correction, self.c)
        self.version += 1
        self.updates += 1

    def _up(self, p: int) -> bool:
        f0, f1 = self.cfg.passes[max(p, 0)]
        return f1 >= f0

    def _refine(self, v: WindowView, err: float, noise: float) -> bool:
        """The refiner's guard on this window (sweep_refine.py); False when it tripped."""
        assert self.refiner is not None
        p = v.last_pass
        lo, hi = self._weights(v.f_lo_hz), self._weights(v.f_hi_hz)
        if self.refiner.observe(slice(lo[0], hi[0] + 2), err, noise, p):
            return True
        self.refiner.flatten(math.log(v.f_hz), self._up(p))
        self.version += 1  # the table changed: wait for windows driven with it
        return False

    def _safety(self, est: Estimate, ref: np.ndarray, f_hz: float, p: int) -> None:
        judge(self, est, ref, f_hz, p)

    def _keep(self, pt: Point) -> None:
        last = self._last_kept.get(pt.pass_index)
        step = math.log2(pt.f_hz / last) if last is not None else math.inf
        # the first estimate wholly in the tail (at the last pass's end frequency) is
        # kept whatever the spacing: the profile ends at the band's edge
        end = len(self.cfg.passes) - 1
        at_end = pt.pass_index == end and pt.f_hz == self.cfg.passes[end][1] and \
            last != pt.f_hz
        if abs(step) >= 1.0 / self.cfg.points_per_octave or at_end:
            self._last_kept[pt.pass_index] = pt.f_hz
            self.points.append(pt)
