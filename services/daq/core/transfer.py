"""Transfer from a reference signal to other channels in a window, by least squares on
the reference and its Hilbert transform (no frequency needed: a sweep's narrowband
response is its own carrier).

For a narrowband reference r(t) with analytic signal z = r + j H{r}, a channel that is
a linear response at that frequency is y = Re(T z) = Re(T) r - Im(T) H{r}; the fit of y
on [r, H{r}] gives T. Units: the channel's per the reference's.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import hilbert


def analytic(ref: np.ndarray) -> np.ndarray:
    """The analytic signal of ref (n,) (FFT-based: edge effects only at the ends)."""
    out: np.ndarray = hilbert(np.asarray(ref, float) - np.mean(ref))
    return out


def window_transfer(z_ref: np.ndarray, channels: np.ndarray) -> np.ndarray:
    """T (C,) complex over one window: z_ref (n,) the reference's analytic signal,
    channels (n, C) real."""
    basis = np.column_stack([z_ref.real, -z_ref.imag, np.ones(len(z_ref))])
    coef, *_ = np.linalg.lstsq(basis, channels, rcond=None)
    out: np.ndarray = coef[0] + 1j * coef[1]
    return out
