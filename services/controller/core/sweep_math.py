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
    order = np.argsort(lines_hz)
    f = np.asarray(lines_hz, float)[order]
    g = regularised_inverse(np.asarray(h)[order], cond_max).h_inv * ((2 * np.pi * f) ** 2
                                                                    )[:, None, None]
    grid = np.asarray(grid_hz, float)
    flat = g.reshape(len(f), 36)
    out = np.empty((len(grid), 36), complex)
    for j in range(36):
        out[:, j] = (np.interp(grid, f, flat[:, j].real)
                     + 1j * np.interp(grid, f, flat[:, j].imag))
    result: np.ndarray = out.reshape(len(grid), 6, 6) / ((2 * np.pi * grid) ** 2)[:, None,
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
