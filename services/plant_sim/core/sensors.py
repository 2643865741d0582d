"""Accelerometers and their acquisition chain (numba kernels).

What a channel measures: the kinematic acceleration of its point P (position r_c on the
platform) along its sensing axis d_c (misaligned by a small seeded rotation), both carried
by the platform:  reading = (R d_c) . (a_O + alpha x R r_c + omega x (omega x R r_c)).
IEPE accelerometers are AC-coupled, so the static 1 g never appears; with
`measure_gravity` the change of gravity's projection as the axis tilts is added,
g ((R d_c)_z - d_c,z), as a real sensor would see it. The linear plant uses the linearised
reading S [a_O; alpha] (+ G angles), S row c = [d_c, r_c x d_c].

Acquisition: volts = sensitivity_c * reading + noise, clipped at +/- range, quantised to
2 range / 2^bits. Noise is white, one-sided density rho (m/s^2)/sqrt(Hz), i.e. a per-sample
sigma = rho sqrt(fs / 2), from a counter-based generator: sample (tick k, channel c) is a
function of (seed, k, c) alone (splitmix64 hashing, Irwin-Hall sum of 8 uniforms), so blocks
reproduce exactly whatever the block size.
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

_GOLDEN = uint64(0x9E3779B97F4A7C15)
_M1 = uint64(0xBF58476D1CE4E5B9)
_M2 = uint64(0x94D049BB133111EB)
_TWO53 = 1.0 / 9007199254740992.0
Arr = np.ndarray  # the kernels' arrays (numba types them from the call, not from these hints)


@njit(cache=True, inline="always")
def _mix(z: np.uint64) -> np.uint64:
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


_LANE = uint64(0xFFFF)
_IH_SCALE: float = np.sqrt(12.0 / 8.0) / 65536.0  # 8 uniforms of 16 bits -> unit variance


@njit(cache=True, inline="always")
def _normal(key: np.uint64, channel: int) -> float:
    """Unit-variance deviate for (key, channel): Irwin-Hall sum of eight 16-bit uniforms
    drawn from two hashes. Gaussian to within a kurtosis of -0.15; tails cut at 4.9 sigma.
    No transcendental functions, so the loop over channels vectorises."""
    h1 = _mix(key ^ (uint64(channel + 1) * _M2))
    h2 = _mix(h1 + _GOLDEN)
    s = (h1 & _LANE) + ((h1 >> uint64(16)) & _LANE) + ((h1 >> uint64(32)) & _LANE) \
        + (h1 >> uint64(48)) + (h2 & _LANE) + ((h2 >> uint64(16)) & _LANE) \
        + ((h2 >> uint64(32)) & _LANE) + (h2 >> uint64(48))
    return (float(s) - 4.0 * 65535.0) * _IH_SCALE  # 8 lanes, each of mean 65535 / 2


@njit(cache=True, inline="always")
def _tick_key(seed: int, tick: int) -> np.uint64:
    return _mix(uint64(seed) + _GOLDEN * uint64(tick + 1))


@njit(cache=True)
def normal(seed: int, tick: int, channel: int) -> float:
    """The noise deviate (unit variance) of (seed, tick, channel) (ints), as digitise_block uses."""
    return _normal(_tick_key(seed, tick), channel)


@njit(cache=True, error_model="numpy")
def digitise_block(volts: Arr, n: int, sens: Arr, scal: Arr, seed: int, k0: int) -> None:
    """volts[:n] (n, C): readings in m/s^2 in, volts out (in place): the acquisition chain.

    sens (C,) V/(m/s^2); scal = [noise sigma m/s^2 per sample, ADC LSB V (0: off),
    ADC range V, g m/s^2 (0: gravity not measured)]. Row t is tick k0 + t. A separate pass
    over the block (not inside the integrator's loop), so it vectorises.
    """
    sigma, lsb, rng = scal[0], scal[1], scal[2]
    nc = volts.shape[1]
    for t in range(n):
        if sigma > 0.0:
            key = _tick_key(seed, k0 + t)
            for c in range(nc):
                volts[t, c] = sens[c] * (volts[t, c] + sigma * _normal(key, c))
        else:
            for c in range(nc):
                volts[t, c] = sens[c] * volts[t, c]
        for c in range(nc):
            v = min(max(volts[t, c], -rng), rng)
            if lsb > 0.0:
                v = np.floor(v / lsb + 0.5) * lsb
            volts[t, c] = v


@njit(cache=True, inline="always", error_model="numpy")
def reading_nonlinear(xdot: Arr, x: Arr, rot: Arr, smat: Arr, dirs: Arr, dr: Arr, g: float,
                      out: Arr, row: int) -> None:
    """out[row, :] <- each channel's kinematic acceleration (m/s^2) along its axis.

    xdot (12,) the state derivative (xdot[6:12] = [a_O, alpha], base axes); x (12,) the
    state (omega = x[9:12]); rot (3, 3) platform->base; smat (C, 6) rows [d, r x d]; dirs
    (C, 3); dr (C, 4) [d . r, r] (quadratic_readout); g: gravity m/s^2 when measured,
    else 0. In platform axes, d . (a + alpha x r + w x (w x r))
    = S [a; alpha] + (d . w)(r . w) - |w|^2 (d . r).
    """
    a0 = rot[0, 0] * xdot[6] + rot[1, 0] * xdot[7] + rot[2, 0] * xdot[8]
    a1 = rot[0, 1] * xdot[6] + rot[1, 1] * xdot[7] + rot[2, 1] * xdot[8]
    a2 = rot[0, 2] * xdot[6] + rot[1, 2] * xdot[7] + rot[2, 2] * xdot[8]
    b0 = rot[0, 0] * xdot[9] + rot[1, 0] * xdot[10] + rot[2, 0] * xdot[11]
    b1 = rot[0, 1] * xdot[9] + rot[1, 1] * xdot[10] + rot[2, 1] * xdot[11]
    b2 = rot[0, 2] * xdot[9] + rot[1, 2] * xdot[10] + rot[2, 2] * xdot[11]
    w0 = rot[0, 0] * x[9] + rot[1, 0] * x[10] + rot[2, 0] * x[11]
    w1 = rot[0, 1] * x[9] + rot[1, 1] * x[10] + rot[2, 1] * x[11]
    w2 = rot[0, 2] * x[9] + rot[1, 2] * x[10] + rot[2, 2] * x[11]
    ww = w0 * w0 + w1 * w1 + w2 * w2
    for c in range(smat.shape[0]):
        d0, d1, d2 = dirs[c, 0], dirs[c, 1], dirs[c, 2]
        v = (smat[c, 0] * a0 + smat[c, 1] * a1 + smat[c, 2] * a2
             + smat[c, 3] * b0 + smat[c, 4] * b1 + smat[c, 5] * b2)
        dw = d0 * w0 + d1 * w1 + d2 * w2
        out[row, c] = v + dw * (dr[c, 1] * w0 + dr[c, 2] * w1 + dr[c, 3] * w2) \
            - ww * dr[c, 0] + g * (rot[2, 0] * d0 + rot[2, 1] * d1 + rot[2, 2] * d2 - d2)


def linear_readout(pos_m: np.ndarray, dirs: np.ndarray, g: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(S (C, 6), G (C, 3)): linearised reading = S [a_O; alpha] + G angles (m/s^2)."""
    s = np.hstack([dirs, np.cross(pos_m, dirs)])
    gmat = g * np.stack([dirs[:, 1], -dirs[:, 0], np.zeros(len(dirs))], axis=1)
    return s, gmat


def quadratic_readout(pos_m: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """(C, 4) [d . r, r] per channel: what reading_nonlinear needs for w x (w x r)."""
    return np.column_stack([np.einsum("ij,ij->i", dirs, pos_m), pos_m])
