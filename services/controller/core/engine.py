"""The plan engine: runs generator procedures (bluesky-plan style) on the tick timeline.

A procedure is a generator that yields instructions and receives answers:
- `Segment`: from its start tick, blend (cosine) the synthesised leg forces from whatever
  they are to `coeffs` over `blend` ticks and hold them until `hold` ticks have passed;
  `windows` are demodulation windows relative to the segment start. The answer is one
  `Measurement` handle per window.
- `Wait(handles)`: suspend until every handle has its result (feedback arrives W blocks
  after the drive of the same ticks); the answer is the list of handles, now complete.
A segment may also carry a `source` (`Source`): a generator of its own forces beside the
lines (the sine sweep, whose frequency moves tick by tick), added to the synthesis from
the segment's start tick and fed every feedback block, cancelled and ramped down with the
lines; it stays until a new plan starts.
Segments are laid end to end on the timeline as soon as they are yielded, so an open-loop
plan (identification) never waits a round trip between steps; while a procedure waits,
the last coefficients are held. The engine knows nothing of the PLC's states: a segment
carries a label and an optional sequencer state that the PLC applies when it begins.
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from microvib.controller.core import kernels as K
from microvib.proto import estimation as est
from microvib.proto.estimation import LineFit


@dataclass
class Window:
    """Fit `freqs_hz` over [offset, offset + ticks) of its segment; tag for the PLC.
    taper "rect" (plain least squares) or "hann" (weighted: rejects transients ringing
    at nearby frequencies, e.g. suspension modes below a 5 Hz line). nuisance_hz: more
    frequencies fitted beside them and dropped (harmonics of the lines), so that what
    the rig adds there does not pass for the lines. check_hz: the nuisances of a second
    fit of the same window (the harmonics without the intermodulation products): how far
    its lines lie from the first fit's is the model's part of the window's uncertainty
    (u_model), which the monitor's judgement counts."""

    offset: int
    ticks: int
    freqs_hz: np.ndarray
    tag: str = ""
    taper: str = "rect"
    nuisance_hz: np.ndarray | None = None
    check_hz: np.ndarray | None = None


class Source(Protocol):
    """Forces beyond the lines' sums of sinusoids, tick by tick (see the module text).
    add() adds its forces (n, 6) N for ticks [k0, k0 + n) into out (zero before begin's
    tick) and returns the peak |force| of out; feed()/missing() get feedback blocks."""

    def begin(self, k: int) -> None: ...

    def add(self, k0: int, out: np.ndarray) -> float: ...

    def feed(self, k0: int, accel: np.ndarray) -> None: ...

    def missing(self, k0: int, n_ticks: int) -> None: ...

    def cancel(self, k: int, ramp_ticks: int) -> None: ...

    def idle(self, k: int) -> bool: ...


class PlanAbort(RuntimeError):
    """Raised by a plan that must end the run (its cause is the text): the PLC aborts."""


@dataclass
class Segment:
    """freqs_hz (L,), coeffs (L, 6) complex leg force phasors, N (L may be 0: zero force);
    source: a Source that begins with this segment (None: keep the present one)."""

    freqs_hz: np.ndarray
    coeffs: np.ndarray
    blend: int
    hold: int
    windows: list[Window] = field(default_factory=list)
    label: str = ""
    state: Any = None
    progress: float | None = None
    source: Source | None = None


@dataclass
class Measurement:
    """A window on the absolute timeline and, once complete, its joint line fit.

    phasors (L, 6) complex and u_noise (L, 6) SI: the fit's line estimates and their
    standard uncertainty from the residual (proto.estimation), empty (0, 6) until `done`;
    fit: the whole LineFit. u_model (L, 6) SI: |phasors - those of the check fit| (Window
    check_hz), zeros without one; the check fit runs when u_model is first read, so that
    a realtime task pays for it in the block that judges the window, not in the block
    that completed it (a 32-line window: ~1 ms each).
    Ticks of a feedback block that never came are left out of the fit (`missing`)."""

    ka: int
    kb: int
    freqs_hz: np.ndarray
    tag: str
    taper: str = "rect"
    nuisance_hz: np.ndarray | None = None
    check_hz: np.ndarray | None = None
    f_uhz: np.ndarray = field(init=False)
    proj: np.ndarray = field(init=False)
    moments: np.ndarray = field(init=False)
    n: int = 0
    missing: list[tuple[int, int]] = field(default_factory=list)  # (k0, n_ticks) lost
    done: bool = False
    phasors: np.ndarray = field(default_factory=lambda: np.zeros((0, 6), complex))
    u_noise: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    fit: LineFit | None = None
    _u_model: np.ndarray | None = field(default=None, init=False, repr=False)
    _check_fit: Callable[[], np.ndarray] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        fitted = self.freqs_hz if self.nuisance_hz is None else np.concatenate(
            [self.freqs_hz, self.nuisance_hz])
        self.f_uhz = K.to_uhz(fitted)
        self.proj = np.zeros((len(fitted), 6), complex)
        self.moments = np.zeros((3, 6))
        if self.check_hz is not None:
            self._check_rows()  # refused now, not when the window completes

    def _check_rows(self) -> np.ndarray:
        """The check fit's rows of this window's statistics: its lines, then its nuisances
        (each one of this window's)."""
        n_lines = len(self.freqs_hz)
        assert self.check_hz is not None
        want = K.to_uhz(self.check_hz)
        rows = np.searchsorted(self.f_uhz[n_lines:], want)
        if np.any(rows >= len(self.f_uhz) - n_lines) or \
                np.any(self.f_uhz[n_lines:][np.minimum(rows, len(self.f_uhz) - n_lines - 1)]
                       != want):
            raise ValueError("check_hz must be some of the window's nuisance_hz")
        return np.concatenate([np.arange(n_lines), n_lines + rows])

    @property
    def gaps(self) -> int:
        """Feedback blocks lost over this window."""
        return len(self.missing)

    def finish(self, fs: int) -> None:
        self.done = True
        n_lines = len(self.freqs_hz)
        if not self.n:
            self.phasors = np.full_like(self.proj[:n_lines], np.nan)
            self.u_noise = np.full(self.proj[:n_lines].shape, np.nan)
            self._u_model = np.zeros(self.u_noise.shape)
            return
        n_ticks = self.kb - self.ka
        present = None
        if self.missing:
            present = np.ones(n_ticks, bool)
            for k0, n in self.missing:
                present[max(0, k0 - self.ka):max(0, k0 + n - self.ka)] = False
        freqs = self.f_uhz / K.UHZ
        anchor = est.anchors(freqs, self.ka, fs)
        # the kernel accumulates with absolute phase; the fit wants it relative to ka
        rel = self.proj * anchor[:, None]
        basis = est.fit_basis(freqs, n_ticks, fs, self.taper, present)
        self.fit = est.solve(basis, rel, self.moments, anchor, self.ka)
        self.phasors, self.u_noise = self.fit.phasors[:n_lines], self.fit.u_noise[:n_lines]
        self._u_model = None
        if self.check_hz is None:
            self._u_model = np.zeros(self.u_noise.shape)
            return
        pick = self._check_rows()

        def check_fit() -> np.ndarray:
            check = est.solve(est.fit_basis(freqs[pick], n_ticks, fs, self.taper, present),
                              rel[pick], self.moments, anchor[pick], self.ka)
            u_model: np.ndarray = np.abs(self.phasors - check.phasors[:n_lines])
            return u_model
        self._check_fit = check_fit

    @property
    def u_model(self) -> np.ndarray:
        """(L, 6) SI, the check fit's disagreement (computed at the first read)."""
        if self._u_model is None:
            if self._check_fit is None:
                return np.zeros((0, 6))  # not complete yet
            self._u_model, self._check_fit = self._check_fit(), None
        return self._u_model


@dataclass
class Wait:
    handles: list[Measurement]


Plan = Generator[Segment | Wait, Any, Any]


@dataclass
class _Synth:
    f_uhz: np.ndarray
    freqs_hz: np.ndarray
    c_from: np.ndarray
    c_to: np.ndarray
    kb: int = 0
    nb: int = 0

    def coeffs_at(self, k: int) -> np.ndarray:
        if k < self.kb:
            s = 0.0
        elif self.nb <= 0 or k >= self.kb + self.nb:
            s = 1.0
        else:
            s = 0.5 - 0.5 * np.cos(np.pi * (k - self.kb) / self.nb)
        result: np.ndarray = self.c_from + s * (self.c_to - self.c_from)
        return result


def _zero_synth() -> _Synth:
    return _Synth(np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 6), complex),
                  np.zeros((0, 6), complex))


class Engine:
    """Schedules a plan's segments, synthesises forces, demodulates feedback."""

    def __init__(self, tick_rate_hz: int, max_lines: int = 256) -> None:
        self.fs = tick_rate_hz
        self.fs_uhz = tick_rate_hz * K.UHZ
        self._z = np.zeros(max_lines, complex)
        self._rot = np.zeros(max_lines, complex)
        self.synth = _zero_synth()
        self.plan: Plan | None = None
        self._answer: Any = None
        self._waiting: Wait | None = None
        self.schedule: deque[tuple[int, Segment]] = deque()
        self.schedule_end = 0
        # Windows not begun yet, by first tick (a heap), and the open ones: a feedback
        # block looks at the open windows only, so its cost does not grow with the dwell.
        self._pending: list[tuple[int, int, Measurement]] = []
        self._open: list[tuple[int, Measurement]] = []
        self._n_windows = 0  # windows scheduled so far: their order of completion
        # Fit bases (proto.estimation.fit_basis) the scheduled windows will need, for the
        # shell to compute ahead, off the task's blocks: (freqs Hz, ticks, taper) each.
        self.basis_requests: list[tuple[np.ndarray, int, str]] = []
        self._requested: set[tuple[tuple[int, ...], int, str]] = set()
        self.finished = False
        self.result: Any = None
        self.current: Segment | None = None
        self.begun: list[Segment] = []
        self.source: Source | None = None

    # --- plans ---------------------------------------------------------------------------
    def start(self, plan: Plan, k_next: int) -> None:
        self.plan, self._answer, self._waiting = plan, None, None
        self.finished, self.result = False, None
        if self.source is not None and self.source.idle(k_next):
            self.source = None
        self.schedule_end = max(self.schedule_end, k_next)

    def cancel(self, k_now: int, ramp_ticks: int) -> None:
        """Drop the plan and its schedule; ramp the forces from their value at k_now to 0."""
        if self.plan is not None:
            self.plan.close()
        self.plan, self._waiting = None, None
        self.schedule.clear()
        self._pending.clear()
        self._open.clear()
        c_now = self.synth.coeffs_at(k_now)
        self.synth = _Synth(self.synth.f_uhz, self.synth.freqs_hz, c_now,
                            np.zeros_like(c_now), k_now, ramp_ticks)
        self.schedule_end = k_now + ramp_ticks
        if self.source is not None:
            self.source.cancel(k_now, ramp_ticks)

    def idle(self, k: int) -> bool:
        """No plan, nothing scheduled, and the forces are zero from tick k on."""
        return (self.plan is None and not self.schedule and k >= self.synth.kb + self.synth.nb
                and not np.any(self.synth.c_to)
                and (self.source is None or self.source.idle(k)))

    def advance(self, k_horizon: int, k_next: int) -> None:
        """Pull instructions until the schedule reaches k_horizon or the plan waits."""
        while self.plan is not None and self.schedule_end < k_horizon:
            if self._waiting is not None:
                if not all(h.done for h in self._waiting.handles):
                    return
                self._answer, self._waiting = self._waiting.handles, None
            try:
                instr = self.plan.send(self._answer)
            except StopIteration as stop:
                self.plan, self.finished, self.result = None, True, stop.value
                return
            self._answer = None
            if isinstance(instr, Wait):
                self._waiting = instr
            else:
                self._answer = self._schedule(instr, max(self.schedule_end, k_next))

    def _schedule(self, seg: Segment, k_start: int) -> list[Measurement]:
        self.schedule.append((k_start, seg))
        self.schedule_end = k_start + max(seg.hold, seg.blend)
        handles = [Measurement(k_start + w.offset, k_start + w.offset + w.ticks, w.freqs_hz,
                               w.tag, w.taper, w.nuisance_hz, w.check_hz) for w in seg.windows]
        for h in handles:
            heapq.heappush(self._pending, (h.ka, self._n_windows, h))
            self._n_windows += 1
            self._request(h.f_uhz, h.kb - h.ka, h.taper)
            if h.check_hz is not None:
                self._request(K.to_uhz(np.concatenate([h.freqs_hz, h.check_hz])),
                              h.kb - h.ka, h.taper)
        return handles

    def _request(self, f_uhz: np.ndarray, n_ticks: int, taper: str) -> None:
        """A fit basis for the shell to compute ahead, unless asked for already."""
        key = (tuple(int(v) for v in f_uhz), n_ticks, taper)
        if key not in self._requested:
            if len(self._requested) > 512:  # the fits' cache holds fewer anyway
                self._requested.clear()
            self._requested.add(key)
            self.basis_requests.append((f_uhz / K.UHZ, n_ticks, taper))

    @property
    def windows(self) -> list[Measurement]:
        """Every window scheduled and not complete, in the order scheduled."""
        return [w for _, w in sorted([*self._open, *((n, w) for _, n, w in self._pending)],
                                     key=lambda e: e[0])]

    def _opening(self, end: int) -> list[tuple[int, Measurement]]:
        """The open windows once those starting before tick `end` are opened."""
        while self._pending and self._pending[0][0] < end:
            _, n, w = heapq.heappop(self._pending)
            self._open.append((n, w))
        return self._open

    # --- synthesis -----------------------------------------------------------------------
    def _begin(self, k_start: int, seg: Segment) -> None:
        c_now = self.synth.coeffs_at(k_start)
        keep = np.any(c_now != 0, axis=1)
        old_f = self.synth.freqs_hz[keep]
        freqs = np.unique(np.concatenate([old_f, np.asarray(seg.freqs_hz, float)]))
        c_from = np.zeros((len(freqs), 6), complex)
        c_to = np.zeros((len(freqs), 6), complex)
        c_from[np.searchsorted(freqs, old_f)] = c_now[keep]
        if len(seg.freqs_hz):
            c_to[np.searchsorted(freqs, seg.freqs_hz)] = seg.coeffs
        self.synth = _Synth(K.to_uhz(freqs), freqs, c_from, c_to, k_start, seg.blend)
        if seg.source is not None:
            self.source = seg.source
            seg.source.begin(k_start)
        self.current = seg
        self.begun.append(seg)

    def synthesise(self, k0: int, out: np.ndarray) -> float:
        """Forces for ticks [k0, k0 + len(out)) into out (B, 6); returns the peak |force|."""
        n = out.shape[0]
        t, peak = 0, 0.0
        while t < n:
            k = k0 + t
            while self.schedule and self.schedule[0][0] <= k:
                self._begin(*self.schedule.popleft())
            stop = n
            if self.schedule:
                stop = min(n, self.schedule[0][0] - k0)
            s = self.synth
            if len(s.f_uhz) == 0:
                out[t:stop] = 0.0
            else:
                p = K.synth_block(k, s.f_uhz, s.c_from, s.c_to, s.kb, s.nb, self.fs_uhz,
                                  out[t:stop], self._z, self._rot)
                peak = max(peak, p)
            t = stop
        if self.source is not None:
            peak = max(peak, self.source.add(k0, out))
        return peak

    # --- demodulation --------------------------------------------------------------------
    def feed(self, k0: int, accel: np.ndarray) -> list[Measurement]:
        """Accumulate a feedback block into the open windows; the ones it completed."""
        end = k0 + accel.shape[0]
        if self.source is not None:
            self.source.feed(k0, accel)
        for _, w in self._opening(end):
            if w.kb > k0:
                w.n += K.lsq_block(k0, accel, w.f_uhz, w.ka, w.kb, self.fs_uhz,
                                   w.taper == "hann", w.proj, w.moments, self._z, self._rot)
        return self._complete(end)

    def missing(self, k0: int, n_ticks: int) -> list[Measurement]:
        """A feedback block that never came: windows over it lose those ticks."""
        end = k0 + n_ticks
        if self.source is not None:
            self.source.missing(k0, n_ticks)
        for _, w in self._opening(end):
            if w.kb > k0:
                w.missing.append((k0, n_ticks))
        return self._complete(end)

    def _complete(self, end: int) -> list[Measurement]:
        done = [(n, w) for n, w in self._open if w.kb <= end]
        if not done:
            return []
        self._open = [(n, w) for n, w in self._open if w.kb > end]
        done.sort(key=lambda e: e[0])
        for _, w in done:
            w.finish(self.fs)
        return [w for _, w in done]
