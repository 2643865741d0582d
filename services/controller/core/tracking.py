"""Tracking filter of a sweep: the 6-DOF response at the drive's own (moving) frequency.

Per feedback block the sufficient statistics of a least-squares fit of
x[k] = a cos(phi[k]) + b sin(phi[k]) + d are accumulated per axis, with phi[k] the drive's
exact phase at tick k (the sweep knows it): a chirp is then demodulated without the
double-frequency image a low-pass of x e^{-j phi} leaves at low frequencies. An estimate
sums the last blocks of a window of max(cycles / f, min_s) (bandwidth proportional to
the frequency) and solves the 3 x 3 normal equations: the phasor A = a - j b per axis
(Re(A e^{j phi}) = x), and its standard uncertainty from the fit's residual.

Cost per block bounded whatever the window: the statistics live in preallocated rings
of running sums (a window's sum is two subtractions) and a window's first block is found
by bisection, so neither a push nor an estimate walks the window's blocks (a realtime
task's 5-tick blocks: 1200 of them in a 6-cycle window at 5 Hz).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BlockStats:
    """One block's fit statistics: gram (3, 3) = X^T X, xty (3, C) = X^T x, xx (C,) =
    sum x^2, n ticks; X = [cos phi, sin phi, 1] (n, 3)."""

    k0: int
    n: int
    gram: np.ndarray
    xty: np.ndarray
    xx: np.ndarray


def block_stats(k0: int, cos_phi: np.ndarray, sin_phi: np.ndarray, accel: np.ndarray
                ) -> BlockStats:
    """Statistics of one block: cos_phi, sin_phi (n,) of the drive phase, accel (n, C) SI."""
    x = np.column_stack([cos_phi, sin_phi, np.ones_like(cos_phi)])
    return BlockStats(k0, len(cos_phi), x.T @ x, x.T @ accel, np.einsum("tc,tc->c", accel,
                                                                       accel))


@dataclass(frozen=True)
class Estimate:
    """phasor (C,) complex SI; u (C,) standard uncertainty of |phasor| (noise), SI;
    first, end: the tracker's sequence numbers of the blocks it sums, [first, end)
    (Tracker.slots gives their ring positions); ka, kb the window's ticks."""

    phasor: np.ndarray
    u: np.ndarray
    first: int
    end: int
    ka: int
    kb: int


def solve_sums(gram: np.ndarray, xty: np.ndarray, xx: np.ndarray, n: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """(phasor (C,), u (C,)) of the fit from summed statistics (gram (3, 3), xty (3, C),
    xx (C,), n ticks)."""
    ginv = np.linalg.pinv(gram)
    coef = ginv @ xty  # (3, C)
    rss = np.maximum(xx - np.einsum("ic,ic->c", coef, xty), 0.0)
    var = rss / max(n - 3, 1)
    u = np.sqrt(var * 0.5 * (ginv[0, 0] + ginv[1, 1]))
    return coef[0] - 1j * coef[1], u


class _Before:
    """Ticks pushed before block s (s in [lo, hi]) as a sequence bisect can search."""

    def __init__(self, tr: Tracker, lo: int, hi: int) -> None:
        self.tr, self.lo, self.hi = tr, lo, hi

    def __len__(self) -> int:
        return self.hi - self.lo + 1

    def __getitem__(self, i: int) -> int:
        return self.tr.ticks_before(self.lo + i)


class Tracker:
    """The last blocks' statistics (at most max_ticks of them, blocks of at least one
    tick) and the estimate over a window. Blocks are numbered by a sequence counter that
    a reset does not restart (a caller keeps records beside them at `slot(seq)`)."""

    def __init__(self, max_ticks: int) -> None:
        self.max_ticks = max_ticks
        self.cap = max_ticks + 2  # every retained block and the running sum before them
        self._k0 = np.zeros(self.cap, np.int64)
        self._n = np.zeros(self.cap, np.int64)
        self._tcum = np.zeros(self.cap, np.int64)  # ticks since the reset, through s
        self._gram = np.zeros((self.cap, 3, 3))
        self._xty: np.ndarray | None = None  # (cap, 3, C) once C is known
        self._xx: np.ndarray | None = None
        self.lo = self.hi = self.reset_at = 0  # retained blocks: [lo, hi)

    def slot(self, seq: int) -> int:
        return seq % self.cap

    def slots(self, first: int, end: int) -> np.ndarray:
        """Ring positions of blocks [first, end) (end - first <= cap)."""
        return np.arange(first, end) % self.cap

    def ticks_before(self, s: int) -> int:
        return 0 if s <= self.reset_at else int(self._tcum[(s - 1) % self.cap])

    def __len__(self) -> int:
        return self.hi - self.lo

    def push(self, stats: BlockStats) -> int:
        """Add a block; its sequence number."""
        if self.hi > self.lo:
            last = (self.hi - 1) % self.cap
            if stats.k0 != self._k0[last] + self._n[last]:
                self.reset()  # a gap: a window never spans missing ticks
        if self._xty is None or self._xty.shape[2] != stats.xty.shape[1]:
            c = stats.xty.shape[1]  # the first block says how many channels (allocated once)
            self._xty, self._xx = np.zeros((self.cap, 3, c)), np.zeros((self.cap, c))
        assert self._xx is not None
        s, i = self.hi, self.hi % self.cap
        empty = s <= self.reset_at
        p = (s - 1) % self.cap
        self._k0[i], self._n[i] = stats.k0, stats.n
        self._tcum[i] = stats.n + (0 if empty else self._tcum[p])
        np.add(stats.gram, 0.0 if empty else self._gram[p], out=self._gram[i])
        np.add(stats.xty, 0.0 if empty else self._xty[p], out=self._xty[i])
        np.add(stats.xx, 0.0 if empty else self._xx[p], out=self._xx[i])
        self.hi += 1
        total = self.ticks_before(self.hi)
        # drop the oldest while the rest still holds max_ticks (at most max_ticks blocks)
        while self.hi - self.lo > 1 and total - self.ticks_before(self.lo + 1) >= self.max_ticks:
            self.lo += 1
        return s

    def reset(self) -> None:
        self.lo = self.reset_at = self.hi

    def first_covering(self, end: int, ticks: int) -> int | None:
        """The newest s such that blocks [s, end) hold at least `ticks` ticks (None:
        the retained blocks hold fewer)."""
        target = self.ticks_before(end) - ticks
        if end <= self.lo or self.ticks_before(self.lo) > target:
            return None
        # ticks_before rises with s: the last s in [lo, end) with ticks_before(s) <= target
        return self.lo + bisect.bisect_right(_Before(self, self.lo, end - 1), target) - 1

    def estimate(self, window_ticks: int) -> Estimate | None:
        """The fit over the newest blocks covering window_ticks (None: not enough yet)."""
        j = self.first_covering(self.hi, window_ticks)
        if j is None:
            return None
        assert self._xty is not None and self._xx is not None
        last = (self.hi - 1) % self.cap
        gram, xty, xx = self._gram[last], self._xty[last], self._xx[last]
        if j > self.reset_at:
            b = (j - 1) % self.cap
            gram, xty, xx = gram - self._gram[b], xty - self._xty[b], xx - self._xx[b]
        n = self.ticks_before(self.hi) - self.ticks_before(j)
        phasor, u = solve_sums(gram, xty, xx, n)
        return Estimate(phasor, u, j, self.hi, int(self._k0[j % self.cap]),
                        int(self._k0[last] + self._n[last]))
