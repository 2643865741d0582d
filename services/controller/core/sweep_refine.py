"""Online refinement of a sweep's inverse FRF (pure core): the correction the loop
learns at each frequency, kept there for the later passes.

The drive's demand at frequency f is r + s (c + d(f)) (sweep.py): the identified inverse
H^-1(f) refined along the reference, H^-1 (I + s d(f) r^H / r^H r), a rank-1 update from
the tracking filter's estimates. d (n, 6) complex, in units of the loop's scale s, lives
on the drive's log-frequency grid x = ln f; with refinement, c keeps the settle's
correction and the passes' go into d.

At every loop update k (an estimate beyond the noise, over a window driven with the
present table, at x_k its mean log frequency; d_k the table's correction the window was
driven with, e_k its error in units of s, shrunk by the noise):
- D_k = d_k - e_k is the secant estimate of the correction the reference needs at x_k
  (the response is linear in the drive: the correction that gave the measured response
  less its error in units of the reference);
- behind: the nodes between the previous update's x_{k-1} (this pass) and x_k get D
  interpolated linearly between D_{k-1} and D_k: what a later pass starts from;
- ahead, in the pass's direction: a node learned in an earlier pass gets the loop's step
  kappa (D_k - d_k) = -kappa e_k on top of what it learned, any other node the plain
  loop's carried correction d_k - kappa e_k. The first pass so drives exactly as without
  refinement (the table ahead of the estimates is the loop's carried correction); a
  later pass (up-down, repeated sweeps) meets each frequency with the correction measured
  there instead of one carried from a window and a feedback delay behind (the plain
  loop's lag through a mode), and its own loop only removes what is left.

Guard, so that refinement never makes the control worse than the plain loop: every
estimate's error is recorded on its window's nodes; in a later pass an estimate over
nodes learned in an earlier one whose error exceeds the error recorded there by
GUARD_FACTOR (and the noise by GUARD_NOISE_K, and GUARD_FLOOR) means the learned table
is not helping: d ahead is set to its value at the window (the plain loop from there
on, `flatten`) and the learned nodes are not used for the rest of that pass
(`rejected` counts it).
"""

from __future__ import annotations

import numpy as np

GUARD_FACTOR = 1.5
GUARD_NOISE_K = 3.0
GUARD_FLOOR = 0.03  # units of s (0.26 dB): smaller errors never trip the table's guard


class Refiner:
    """The learned correction table d over the grid (log frequencies x (n,)), its guard."""

    def __init__(self, log_grid: np.ndarray, compression: float) -> None:
        self.x = np.asarray(log_grid, float)
        n = len(self.x)
        self.kappa = compression
        self.d = np.zeros((n, 6), complex)
        self.err = np.full(n, np.nan)  # the last error seen at each node (units of s)
        self.err_pass = np.full(n, -2)  # the pass it was seen in (-1: settle)
        self.off_pass = -3  # refinement off for the rest of this pass (guard)
        self.updates = 0
        self.rejected = 0
        self._last: tuple[int, float, np.ndarray] | None = None  # pass, x_k, D_k

    def at(self, i: int, w: float) -> np.ndarray:
        """d (6,) at the interpolation point (i, w) (sweep.Sweep._weights)."""
        out: np.ndarray = (1 - w) * self.d[i] + w * self.d[i + 1]
        return out

    def _at_x(self, x: float) -> np.ndarray:
        out: np.ndarray = np.array([np.interp(x, self.x, self.d[:, a].real)
                                    + 1j * np.interp(x, self.x, self.d[:, a].imag)
                                    for a in range(6)])
        return out

    def observe(self, nodes: slice, err: float, noise: float, p: int) -> bool:
        """An estimate over the nodes (its window's span) with its error and noise level
        (units of s) in pass p; False when the guard trips (the caller flattens d)."""
        seen = self.err_pass[nodes]
        earlier = (seen >= 0) & (seen < p) & np.isfinite(self.err[nodes])
        if p >= 0 and p != self.off_pass and earlier.any():
            before = float(np.nanmax(self.err[nodes][earlier]))
            if err > max(GUARD_FACTOR * before + GUARD_NOISE_K * noise, GUARD_FLOOR):
                self.off_pass = p
                self.rejected += 1
                return False
        self.err[nodes], self.err_pass[nodes] = err, p
        return True

    def update(self, p: int, up: bool, x_k: float, used: np.ndarray, full: np.ndarray,
               max_abs: float) -> None:
        """Loop update k in pass p (module text): x_k ln Hz, the table's correction the
        window was driven with (6,), the full step -e_k (6,), the bound on |d| per axis
        (the loop's own on its correction)."""
        target = used + full
        last = self._last if self._last is not None and self._last[0] == p else None
        if last is not None and last[1] != x_k:
            _, x0, d0 = last
            lo, hi = sorted((x0, x_k))
            behind = (self.x >= lo) & (self.x <= hi)
            t = (self.x[behind] - x0) / (x_k - x0)
            self.d[behind] = d0[None, :] + t[:, None] * (target - d0)[None, :]
        ahead = self.x > x_k if up else self.x < x_k
        learned = ahead & (self.err_pass >= 0) & (self.err_pass < p) & (p != self.off_pass)
        self.d[learned] += self.kappa * full
        self.d[ahead & ~learned] = used + self.kappa * full
        mag = np.abs(self.d)
        self.d = np.where(mag > max_abs, self.d / np.maximum(mag, 1e-300) * max_abs, self.d)
        self._last = (p, x_k, target)
        self.updates += 1

    def flatten(self, x: float, up: bool) -> None:
        """The guard: d ahead of x set to its value there (the plain loop's carry)."""
        here = self._at_x(x)
        ahead = self.x >= x if up else self.x <= x
        self.d[ahead] = here
