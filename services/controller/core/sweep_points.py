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
