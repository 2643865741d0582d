"""The records of a sweep source (sweep.py): a drive block's, a profile point's, an
abort's ramp-down."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Block:
    """What a drive block was, for its feedback: phase (cos, sin) per tick, the mean
    frequency (Hz), ramp (min), reference (a n r) and scale (a n s) means, the
    correction's version, the pass (-1: ramp or settle), the commanded |C| per leg, the
    loop's correction in use at its end (c + d(f), units of s: sweep_refine.py)."""

    k0: int
    cos: np.ndarray
    sin: np.ndarray
    f_hz: float
    a_min: float
    ref: np.ndarray
    scale: np.ndarray
    version: int
    pass_index: int
    force_n: np.ndarray
    notch: float
    corr: np.ndarray = field(default_factory=lambda: np.zeros(6, complex))


@dataclass
class Point:
    """One profile point: window [ka, kb), f Hz, phasor (6,) and u (6,) SI, reference
    (6,) complex SI (notched: n r), scale (6,) SI, notch factor, |C| per leg (6,) N, the
    limit channels' values and limits (L,) SI (sweep_limits.Limits's order)."""

    pass_index: int
    ka: int
    kb: int
    f_hz: float
    phasor: np.ndarray
    u: np.ndarray
    ref: np.ndarray
    scale: np.ndarray
    notch: float
    force_n: np.ndarray
    limit_value: np.ndarray = field(default_factory=lambda: np.zeros(0))
    limit: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass
class Cancel:
    k: int
    ticks: int
    f_hz: float
    a: float


@dataclass(frozen=True)
class WindowView:
    """A tracking window's drive records reduced (weights: ticks per block): n ticks,
    mean f_hz, its lowest and highest block f_lo_hz, f_hi_hz, the lowest ramp a_min,
    mean reference ref (6,) complex and scale (6,), mean notch, mean correction corr (6,)
    complex, the largest |C| per leg force_n (6,), the newest block's pass and the
    oldest's correction version (versions only grow: all current iff the oldest is)."""

    n: float
    f_hz: float
    f_lo_hz: float
    f_hi_hz: float
    a_min: float
    ref: np.ndarray
    scale: np.ndarray
    notch: float
    corr: np.ndarray
    force_n: np.ndarray
    last_pass: int
    oldest_version: int
    passes_ok: bool  # every block in the newest block's pass, the one before, or -1


class BlockRing:
    """The fed blocks' records in preallocated arrays at the tracker's slots, so that a
    window's reduction is a few vectorised sums over its slots (no per-block Python)."""

    def __init__(self, cap: int) -> None:
        self.n = np.zeros(cap)
        self.f_hz = np.zeros(cap)
        self.a_min = np.zeros(cap)
        self.notch = np.zeros(cap)
        self.version = np.zeros(cap, np.int64)
        self.pass_index = np.zeros(cap, np.int64)
        self.ref = np.zeros((cap, 6), complex)
        self.scale = np.zeros((cap, 6))
        self.force = np.zeros((cap, 6))
        self.corr = np.zeros((cap, 6), complex)

    def put(self, i: int, b: Block) -> None:
        self.n[i], self.f_hz[i], self.a_min[i], self.notch[i] = len(b.cos), b.f_hz, \
            b.a_min, b.notch
        self.version[i], self.pass_index[i] = b.version, b.pass_index
        self.ref[i], self.scale[i], self.force[i], self.corr[i] = b.ref, b.scale, \
            b.force_n, b.corr

    def view(self, slots: np.ndarray) -> WindowView:
        """The records at slots (m,), oldest first."""
        w = self.n[slots]
        tot = float(w.sum())
        p = int(self.pass_index[slots[-1]])
        ps = self.pass_index[slots]
        f = self.f_hz[slots]

        def mean(x: np.ndarray) -> np.ndarray:
            # einsum, not @: a BLAS product this size woke OpenBLAS's threads (ms on a
            # loaded host; proto/realtime.blas_threads)
            out: np.ndarray = np.einsum("i,i...->...", w, x[slots]) / tot
            return out

        return WindowView(
            tot, float(mean(self.f_hz)), float(f.min()), float(f.max()),
            float(self.a_min[slots].min()), mean(self.ref), mean(self.scale),
            float(mean(self.notch)), mean(self.corr), self.force[slots].max(axis=0), p,
            int(self.version[slots[0]]),
            bool(np.all((ps == -1) | (ps == p) | (ps == p - 1))))
