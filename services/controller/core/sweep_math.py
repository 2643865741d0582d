"""Small pure helpers of the sweep: the inverse-FRF table, the loop's scale per axis and
the dB band verdict (used by sweep.py, sweep_profile.py and sweep_cmd.py)."""

from __future__ import annotations

import numpy as np

from microvib.controller.core.drive import regularised_inverse


def inverse_table(lines_hz: np.ndarray, h: np.ndarray, grid_hz: np.ndarray,
                  cond_max: float) -> np.ndarray:
    """H^-1 (n, 6, 6) on grid_hz (n,) from H (L, 6, 6) measured at lines_hz (L,),
    regularised above cond_max (drive.py). The inverse is interpolated, not H: w^2 H^-1
    of a rigid body on springs is -(K + j w C - w^2 M) J^-T, a quadratic in w without
    resonances, so linear interpolation of it in f is good where H itself, peaking at
    a lightly damped mode between two lines, is not."""
    return table_on_grid(*scaled_inverse(lines_hz, h, cond_max), grid_hz)


def scaled_inverse(lines_hz: np.ndarray, h: np.ndarray, cond_max: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(f (L,) ascending, w^2 H^-1 (L, 6, 6)): inverse_table's interpolant. The SVD of
    every line is the cost (tens of ms for a multisine's hundreds of lines), so the PLC
    keeps it per FRF (frf.Frf.scaled_inverse) instead of paying it in Start."""
    order = np.argsort(lines_hz)
    f = np.asarray(lines_hz, float)[order]
    g = regularised_inverse(np.asarray(h)[order], cond_max).h_inv * ((2 * np.pi * f) ** 2
                                                                    )[:, None, None]
    return f, g


def table_on_grid(f: np.ndarray, g: np.ndarray, grid_hz: np.ndarray) -> np.ndarray:
    """H^-1 (n, 6, 6) on grid_hz (n,) from scaled_inverse's (f, g): linear in f between
    the lines, the end values beyond them (as np.interp), all 36 terms at once."""
    grid = np.asarray(grid_hz, float)
    x = np.clip(grid, f[0], f[-1])
    hi = np.clip(np.searchsorted(f, x, side="right"), 1, max(len(f) - 1, 1))
    lo = hi - 1 if len(f) > 1 else np.zeros_like(hi)
    span = f[hi] - f[lo]
    w = np.where(span > 0, (x - f[lo]) / np.where(span > 0, span, 1.0), 0.0)[:, None, None]
    result: np.ndarray = ((1 - w) * g[lo] + w * g[hi]) / ((2 * np.pi * grid) ** 2)[:, None,
                                                                                   None]
    return result


def scale_of(ref: np.ndarray, radius_m: float) -> np.ndarray:
    """(6,) the loop's scale per axis: the largest reference of the kind (the other kind
    through radius_m where a kind has none), SI."""
    amp = np.abs(ref)
    t = max(float(amp[:3].max()), float(amp[3:].max()) * radius_m)
    return np.array([t] * 3 + [t / radius_m] * 3)


def band_status(amp: float, u: float, ref: float, alarm_db: float, abort_db: float) -> str:
    """pass / uncertain / alarm / abort of an amplitude against +/- dB bands around ref:
    out of a band when beyond it by 5 u, pass when inside the alarm band by 2 u."""
    def outside(db: float, k: float) -> bool:
        return amp - k * u > ref * 10 ** (db / 20) or amp + k * u < ref * 10 ** (-db / 20)

    if outside(abort_db, 5.0):
        return "abort"
    if outside(alarm_db, 5.0):
        return "alarm"
    return "uncertain" if outside(alarm_db, -2.0) else "pass"
