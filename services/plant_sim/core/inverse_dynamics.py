"""Inverse dynamics for line spectra: the paper's eq. (9) with the errata fixed.

Eq. (9) reads F = J^-T [M q-ddot + C q-dot + K q]. For one spectral line of angular
frequency w and complex 6-DOF acceleration amplitude A at O (a(t) = Re(A e^{jwt})), the
pose and velocity amplitudes are q = -A / w^2 and q-dot = A / (jw) (erratum 6), so

    F = J^-T [M A + C A / (jw) - K A / w^2] = J^-T Z(w) Q,   Z(w) = K - w^2 M + jw C,

with M, C, K, J the linearisation at home (erratum 3: C holds the leg damping c J^T J;
erratum 4: K includes the unloading springs; erratum 5: M includes the actuator movers).
At micro-vibration amplitudes (nanometres to micrometres) the linearisation is exact to
far below the 1 % the co-simulation is judged at, and it makes eq. (9) exactly the
inverse of the model FRF: H(w) F = A with H = -w^2 Z(w)^-1 J^T.

Amplifier lag: eq. (9) gives the force the legs must *apply*. The paper's eq. (9) does
not compensate the current amplifier; with a first-order amplifier of bandwidth f_c the
applied force is F_cmd / (1 + j f/f_c), which at 120 Hz and f_c = 2 kHz is a 0.2 % amplitude
loss and a 3.4 deg lag (1 kHz: 0.7 %, 6.8 deg). `amplifier_command_n` pre-compensates it
(F_cmd = F / G(f), G the amplifier's response, continuous or sampled at the tick): a known,
linear part of the drive chain, kept apart from eq. (9) so both can be shown.

Units: SI throughout; rows of `accel` are [ax ay az] m/s^2 then [arx ary arz] rad/s^2.
"""

from __future__ import annotations

import numpy as np

from microvib.plant_sim.core.linear import LinearModel, linear_model
from microvib.plant_sim.core.rig import Rig


def _omega(freqs_hz: np.ndarray) -> np.ndarray:
    w = 2.0 * np.pi * np.asarray(freqs_hz, dtype=float)
    if w.ndim != 1 or np.any(w <= 0):
        raise ValueError(f"freqs_hz must be a 1-D array of positive frequencies, got {freqs_hz}")
    return w


def line_forces_n(
    mass: np.ndarray,
    damping: np.ndarray,
    stiffness: np.ndarray,
    jacobian: np.ndarray,
    freqs_hz: np.ndarray,
    accel: np.ndarray,
) -> np.ndarray:
    """Complex leg force amplitudes (L, 6), N, for line accelerations `accel` (L, 6).

    mass, damping, stiffness: (6, 6) M, C, K at home in q = [x y z rx ry rz] (SI);
    jacobian: (6, 6) J (row i = leg i); freqs_hz: (L,); accel: complex (L, 6) amplitudes
    at O (m/s^2, rad/s^2). Row l is F for line l: F = J^-T [M A + C A/(jw) - K A/w^2].
    """
    w = _omega(freqs_hz)
    accel = np.asarray(accel, dtype=complex)
    if accel.shape != (w.size, 6):
        raise ValueError(f"accel must have shape ({w.size}, 6), got {accel.shape}")
    q = -accel / (w[:, None] ** 2)
    qdot = accel / (1j * w[:, None])
    generalised = accel @ np.asarray(mass).T + qdot @ np.asarray(damping).T
    generalised += q @ np.asarray(stiffness).T
    return np.linalg.solve(np.asarray(jacobian, dtype=float).T, generalised.T).T


def amplifier_command_n(
    force_n: np.ndarray,
    freqs_hz: np.ndarray,
    bandwidth_hz: float | None,
    tick_s: float | None = None,
) -> np.ndarray:
    """Commands (L, 6) that make a first-order amplifier apply `force_n` (L, 6) at each line.

    tick_s None: the continuous lag 1 / (1 + j f / f_c). With tick_s: the command is held
    over each tick (zero-order hold) and the force is read at the tick instants, i.e. the
    exact sampled response (1 - a) / (z - a), a = exp(-2 pi f_c tick_s), z = exp(j w tick_s)
    (its one-tick delay included). At 120 Hz, 1 kHz and 5 kHz the two differ by 0.085 % in
    amplitude. bandwidth_hz None or inf: an ideal force source, the commands are the forces.
    """
    force = np.asarray(force_n, dtype=complex)
    if bandwidth_hz is None or not np.isfinite(bandwidth_hz):
        return force.copy()
    if bandwidth_hz <= 0:
        raise ValueError(f"bandwidth_hz must be > 0, got {bandwidth_hz}")
    w = _omega(freqs_hz)
    if tick_s is None:
        gain = 1.0 / (1.0 + 1j * w / (2.0 * np.pi * bandwidth_hz))
    else:
        a = np.exp(-2.0 * np.pi * bandwidth_hz * tick_s)
        gain = (1.0 - a) / (np.exp(1j * w * tick_s) - a)
    return force / gain[:, None]


def model_mck(model: LinearModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(M, C, K, J), each (6, 6), of a LinearModel: what eq. (9) needs."""
    return model.m, model.c, model.k, model.jac


def rig_line_forces_n(rig: Rig, freqs_hz: np.ndarray, accel: np.ndarray) -> np.ndarray:
    """Eq. (9) leg forces (L, 6) N for `rig`'s linearisation at home; see line_forces_n."""
    return line_forces_n(*model_mck(linear_model(rig)), freqs_hz, accel)
