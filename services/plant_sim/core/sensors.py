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


@njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> uint64(30))) * _M1
    z = (z ^ (z >> uint64(27))) * _M2
    return z ^ (z >> uint64(31))


_LANE = uint64(0xFFFF)
_IH_SCALE = np.sqrt(12.0 / 8.0) / 65536.0  # 8 uniforms of 16 bits -> unit variance


@njit(cache=True, inline="always")
def _normal(key, channel):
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
def _tick_key(seed, tick):
    return _mix(uint64(seed) + _GOLDEN * uint64(tick + 1))


@njit(cache=True)
def normal(seed, tick, channel):
    """The noise deviate (unit variance) of (seed, tick, channel) (ints), as digitise uses."""
    return _normal(_tick_key(seed, tick), channel)


@njit(cache=True, inline="always", error_model="numpy")
def digitise(reading, nc, sens, scal, seed, tick, out, row):
    """out[row, :nc] V <- the acquisition chain applied to reading[:nc] m/s^2.

    sens (C,) V/(m/s^2); scal = [noise sigma m/s^2 per sample, ADC LSB V (0: off),
    ADC range V, g m/s^2 (0: gravity not measured)].
    """
    sigma, lsb, rng = scal[0], scal[1], scal[2]
    if sigma > 0.0:
        key = _tick_key(seed, tick)
        for c in range(nc):
            out[row, c] = sens[c] * (reading[c] + sigma * _normal(key, c))
    else:
        for c in range(nc):
            out[row, c] = sens[c] * reading[c]
    for c in range(nc):
        v = min(max(out[row, c], -rng), rng)
        if lsb > 0.0:
            v = np.floor(v / lsb + 0.5) * lsb
        out[row, c] = v


@njit(cache=True, inline="always", error_model="numpy")
def reading_nonlinear(xdot, x, rot, pos, dirs, g, out):
    """out (C,) <- each channel's kinematic acceleration (m/s^2) along its axis, nonlinear.

    xdot (12,) the state derivative (xdot[6:12] = [a_O, alpha]); x (12,) the state
    (omega = x[9:12]); rot (3, 3) platform->base; pos, dirs (C, 3) platform frame;
    g: gravity m/s^2 when measured, else 0.
    """
    w0, w1, w2 = x[9], x[10], x[11]
    for c in range(pos.shape[0]):
        r0 = rot[0, 0] * pos[c, 0] + rot[0, 1] * pos[c, 1] + rot[0, 2] * pos[c, 2]
        r1 = rot[1, 0] * pos[c, 0] + rot[1, 1] * pos[c, 1] + rot[1, 2] * pos[c, 2]
        r2 = rot[2, 0] * pos[c, 0] + rot[2, 1] * pos[c, 1] + rot[2, 2] * pos[c, 2]
        d0 = rot[0, 0] * dirs[c, 0] + rot[0, 1] * dirs[c, 1] + rot[0, 2] * dirs[c, 2]
        d1 = rot[1, 0] * dirs[c, 0] + rot[1, 1] * dirs[c, 1] + rot[1, 2] * dirs[c, 2]
        d2 = rot[2, 0] * dirs[c, 0] + rot[2, 1] * dirs[c, 1] + rot[2, 2] * dirs[c, 2]
        wr0, wr1, wr2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0
        a0 = xdot[6] + xdot[10] * r2 - xdot[11] * r1 + w1 * wr2 - w2 * wr1
        a1 = xdot[7] + xdot[11] * r0 - xdot[9] * r2 + w2 * wr0 - w0 * wr2
        a2 = xdot[8] + xdot[9] * r1 - xdot[10] * r0 + w0 * wr1 - w1 * wr0
        out[c] = d0 * a0 + d1 * a1 + d2 * a2 + g * (d2 - dirs[c, 2])


def linear_readout(pos_m: np.ndarray, dirs: np.ndarray, g: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(S (C, 6), G (C, 3)): linearised reading = S [a_O; alpha] + G angles (m/s^2)."""
    s = np.hstack([dirs, np.cross(pos_m, dirs)])
    gmat = g * np.stack([dirs[:, 1], -dirs[:, 0], np.zeros(len(dirs))], axis=1)
    return s, gmat
