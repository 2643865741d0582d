"""Notching of a sweep (pure core): its limit channels and the notch factor n <= 1 that
lowers the reference on every axis together.

- Leg force (limit L_f(f), N): feed-forward, the commanded leg phasors C being known:
  n_f = L_f / max_j |C_j| (C without the notch).
- Response channel i (gain g_i (6,): its amplitude per 6-DOF acceleration at O; limit
  L_i(f), SI): the loop holds the response to the notched reference n r, so the
  channel's response per unit notch is predicted as q_i = max(|g_i . r(f)|,
  |g_i . r(f) + s(f) eps_i|),
  eps_i the last estimate's excess over the notched reference (g_i . (A - n r)) in units
  of the loop's translational scale s, shrunk by noise_k standard uncertainties (no
  reaction inside the noise): n_i = L_i / q_i. A channel with a reference is so held
  feed-forward and its remaining error (the loop's lag through a mode) by measurement;
  one without (a cross axis) by measurement alone.

Tables on the drive's frequency grid, interpolated with the sweep's weights (i, w):
the value at f is (1 - w) t[i] + w t[i + 1].
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Limit = Callable[[np.ndarray], np.ndarray]  # freqs (n,) Hz -> (n,) limit, SI (N for legs)


@dataclass(frozen=True)
class ResponseChannel:
    """A response limit: its name (an axis or a DAQ channel), gain (6,) (amplitude per
    6-DOF acceleration at O, SI), limit profile (SI) and the SI unit's name."""

    name: str
    gain: np.ndarray
    limit: Limit
    unit: str


class Limits:
    """The limit channels of one sweep: "leg_force" (when given) then the responses."""

    def __init__(self, grid_hz: np.ndarray, force_limit: Limit | None,
                 response: list[ResponseChannel], noise_k: float) -> None:
        self.force_tab = None if force_limit is None else np.asarray(force_limit(grid_hz),
                                                                     float)
        self.response = response
        self.resp_tab = np.array([np.asarray(r.limit(grid_hz), float) for r in response]
                                 ).reshape(len(response), len(grid_hz))
        self.gain = np.array([r.gain for r in response], float).reshape(len(response), 6)
        self.eps = np.zeros(len(response), complex)
        self.noise_k = noise_k
        self.names = (["leg_force"] if self.force_tab is not None else []) + [
            r.name for r in response]
        self.units = (["N"] if self.force_tab is not None else []) + [r.unit for r in
                                                                      response]

    @property
    def any(self) -> bool:
        return bool(self.names)

    def at(self, i: int, w: float) -> np.ndarray:
        """(L,) every limit channel's limit at the interpolation point (i, w), SI."""
        tabs = ([self.force_tab] if self.force_tab is not None else []) + list(self.resp_tab)
        return np.array([(1 - w) * t[i] + w * t[i + 1] for t in tabs], float)

    def notch(self, i: int, w: float, legs: np.ndarray, r: np.ndarray, s: np.ndarray
              ) -> float:
        """n at (i, w) for leg phasors legs (6,) N, reference r (6,) and scale s (6,) SI."""
        lim = self.at(i, w)
        n, j = 1.0, 0
        if self.force_tab is not None:
            peak = float(np.abs(legs).max())
            n = min(n, lim[0] / peak) if peak > 0 else n
            j = 1
        for k in range(len(self.response)):
            # the reference's part alone caps the notched reference at the limit; a
            # measured excess only lowers it further (a response below its reference is
            # the loop's to raise, not the notch's to allow beyond the limit)
            rg = complex(self.gain[k] @ r)
            q = max(abs(rg), abs(rg + s[0] * self.eps[k]))
            if q > 0:
                n = min(n, float(lim[j + k]) / q)
        return n

    def observe(self, phasor: np.ndarray, u: np.ndarray, ref: np.ndarray,
                scale: np.ndarray) -> None:
        """A full-amplitude estimate: phasor, u (6,) SI; the window's notched reference
        ref (6,) complex and scale (6,) SI."""
        if scale[0] <= 0:
            return
        for k, g in enumerate(self.gain):
            excess = complex(g @ (phasor - ref)) / scale[0]
            noise = self.noise_k * float(np.sqrt(np.sum((g * u) ** 2))) / scale[0]
            mag = abs(excess)
            self.eps[k] = excess * max(0.0, 1.0 - noise / mag) if mag > 0 else 0.0

    def values(self, phasor: np.ndarray, force_n: np.ndarray) -> np.ndarray:
        """(L,) every limit channel's value at an estimate: the largest commanded leg
        force (N), the responses' tracked amplitudes (SI)."""
        head = [float(np.max(force_n))] if self.force_tab is not None else []
        return np.array(head + [abs(complex(g @ phasor)) for g in self.gain], float)
