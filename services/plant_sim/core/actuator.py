"""Voice-coil actuators: command conditioning, saturation and the drive watchdog.

A leg's force command (N) becomes a coil-current demand i_cmd = F / Kf_nominal (the
amplifier is calibrated with the nominal force constant), clamped at the peak force; the
current follows i_cmd through a first-order amplifier (pole 2 pi f_amp, exact within each
tick, see kernels.py) and the leg produces F = Kf_leg i, where Kf_leg carries the per-leg
spread. Non-finite commands are treated as 0 N and flagged as saturated.

Watchdog (emulated time, like an EtherCAT sync-manager watchdog): ticks stepped with
`fresh=False` hold the last fresh command; after `watchdog_s` of them the watchdog trips and
the held command ramps linearly to zero over `ramp_down_s`. The next fresh tick clears it.

State layout (float64 array, `new_state()`): [0] ticks without a fresh command, [1] tripped
(0/1), [2:8] the held command, N.
"""

from __future__ import annotations

import numpy as np
from numba import njit

N_STATE = 8


def new_state() -> np.ndarray:
    """A fresh watchdog/hold state (see the module docstring)."""
    return np.zeros(N_STATE)


@njit(cache=True)
def condition_block(cmd: np.ndarray, n: int, fresh: bool, st: np.ndarray, peak_n: float,
                    wd_ticks: int, ramp_ticks: int, out: np.ndarray) -> tuple[int, int]:
    """out[:n] (N) <- the force demand actually applied per tick; returns (saturated leg
    bitmask, watchdog tripped in this block as 0/1).

    cmd (>= n, 6) N (ignored when fresh is False); st: state (N_STATE,), updated in place.
    """
    sat = 0
    tripped = 0
    for t in range(n):
        if fresh:
            st[0] = 0.0
            st[1] = 0.0
            for j in range(6):
                c = cmd[t, j]
                if not np.isfinite(c):
                    c = 0.0
                    sat |= 1 << j
                st[2 + j] = c
            scale = 1.0
        else:
            st[0] += 1.0
            over = st[0] - wd_ticks
            if over > 0.0:
                st[1] = 1.0
                scale = max(0.0, 1.0 - over / ramp_ticks)
            else:
                scale = 1.0
        if st[1] > 0.0:
            tripped = 1
        for j in range(6):
            f = st[2 + j] * scale
            if f > peak_n:
                f = peak_n
                sat |= 1 << j
            elif f < -peak_n:
                f = -peak_n
                sat |= 1 << j
            out[t, j] = f
    return sat, tripped
