"""Tracking filter of a sweep: the 6-DOF response at the drive's own (moving) frequency.

Per feedback block the sufficient statistics of a least-squares fit of
x[k] = a cos(phi[k]) + b sin(phi[k]) + d are accumulated per axis, with phi[k] the drive's
exact phase at tick k (the sweep knows it): a chirp is then demodulated without the
double-frequency image a low-pass of x e^{-j phi} leaves at low frequencies. An estimate
sums the last blocks of a window of max(cycles / f, min_s) (bandwidth proportional to
the frequency) and solves the 3 x 3 normal equations: the phasor A = a - j b per axis
(Re(A e^{j phi}) = x), and its standard uncertainty from the fit's residual.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BlockStats:
    """One block's fit statistics: gram (3, 3) = X^T X, xty (3, C) = X^T x, xx (C,) =
    sum x^2, n ticks; X = [cos phi, sin phi, 1] (n, 3); tag: the drive's record."""

    k0: int
    n: int
    gram: np.ndarray
    xty: np.ndarray
    xx: np.ndarray
    tag: object


def block_stats(k0: int, cos_phi: np.ndarray, sin_phi: np.ndarray, accel: np.ndarray,
                tag: object = None) -> BlockStats:
    """Statistics of one block: cos_phi, sin_phi (n,) of the drive phase, accel (n, C) SI."""
    x = np.column_stack([cos_phi, sin_phi, np.ones_like(cos_phi)])
    return BlockStats(k0, len(cos_phi), x.T @ x, x.T @ accel, np.einsum("tc,tc->c", accel,
                                                                       accel), tag)


@dataclass(frozen=True)
class Estimate:
    """phasor (C,) complex SI; u (C,) standard uncertainty of |phasor| (noise), SI;
    blocks: the statistics it sums (oldest first); ka, kb the window's ticks."""

    phasor: np.ndarray
    u: np.ndarray
    blocks: list[BlockStats]
    ka: int
    kb: int


def solve(blocks: list[BlockStats]) -> Estimate:
    """The joint fit over contiguous blocks (at least 4 ticks in all)."""
    gram = sum((b.gram for b in blocks), np.zeros((3, 3)))
    xty = sum((b.xty for b in blocks), np.zeros_like(blocks[0].xty))
    xx = sum((b.xx for b in blocks), np.zeros_like(blocks[0].xx))
    return solve_sums(gram, xty, xx, sum(b.n for b in blocks), blocks)


def solve_sums(gram: np.ndarray, xty: np.ndarray, xx: np.ndarray, n: int,
               blocks: list[BlockStats]) -> Estimate:
    """The fit from summed statistics (gram (3, 3), xty (3, C), xx (C,), n ticks)."""
    ginv = np.linalg.pinv(gram)
    coef = ginv @ xty  # (3, C)
    rss = np.maximum(xx - np.einsum("ic,ic->c", coef, xty), 0.0)
    var = rss / max(n - 3, 1)
    u = np.sqrt(var * 0.5 * (ginv[0, 0] + ginv[1, 1]))
    return Estimate(coef[0] - 1j * coef[1], u, list(blocks), blocks[0].k0,
                    blocks[-1].k0 + blocks[-1].n)


class Tracker:
    """The last blocks' statistics (at most max_ticks) and the estimate over a window.

    Running sums beside every block make a window's sum two subtractions, whatever its
    number of blocks (a 2 ms task's 10-tick blocks: 150 in a 6-cycle window at 20 Hz)."""

    def __init__(self, max_ticks: int) -> None:
        self.max_ticks = max_ticks
        self.blocks: deque[BlockStats] = deque()
        self._cum: deque[tuple[np.ndarray, np.ndarray, np.ndarray, int]] = deque()
        self._base: tuple[np.ndarray, np.ndarray, np.ndarray, int] | None = None
        self._ticks = 0

    def push(self, stats: BlockStats) -> None:
        if self.blocks and stats.k0 != self.blocks[-1].k0 + self.blocks[-1].n:
            self.reset()  # a gap: a window never spans missing ticks
        prev = self._cum[-1] if self._cum else self._base
        if prev is None:
            prev = (np.zeros((3, 3)), np.zeros_like(stats.xty), np.zeros_like(stats.xx), 0)
        self.blocks.append(stats)
        self._cum.append((prev[0] + stats.gram, prev[1] + stats.xty, prev[2] + stats.xx,
                          prev[3] + stats.n))
        self._ticks += stats.n
        while self.blocks and self._ticks - self.blocks[0].n >= self.max_ticks:
            self._ticks -= self.blocks.popleft().n
            self._base = self._cum.popleft()

    def reset(self) -> None:
        self.blocks.clear()
        self._cum.clear()
        self._base = None
        self._ticks = 0

    def estimate(self, window_ticks: int) -> Estimate | None:
        """The fit over the newest blocks covering window_ticks (None: not enough yet)."""
        ticks = 0
        for j in range(len(self.blocks) - 1, -1, -1):
            ticks += self.blocks[j].n
            if ticks >= window_ticks:
                last = self._cum[-1]
                before = self._cum[j - 1] if j > 0 else self._base
                if before is None:
                    sums = last
                else:
                    sums = (last[0] - before[0], last[1] - before[1], last[2] - before[2],
                            last[3] - before[3])
                blocks = [self.blocks[i] for i in range(j, len(self.blocks))]
                return solve_sums(*sums, blocks)
        return None
