"""Block kernels: n ticks of the nonlinear (RK4) or linear (ZOH) plant, allocation-free.

Tick convention (shared with linear.frf_model): tick k covers [t_k, t_k + dt). Its outputs
(true acceleration at O, applied force, sensor volts) are sampled at t_k, before the tick's
command acts; the command demand u[k] is then held over the tick (ZOH) while the coil
current relaxes towards it: i(t_k + tau) = i_cmd + (i_k - i_cmd) exp(-w_amp tau), exactly.

Nonlinear: classic RK4 of the 12 mechanical states. The actuator force within a tick is
c + b exp(-w tau) (c the demand, b its distance from the current at t_k), too fast for RK4's
Simpson-like quadrature (w dt = 1.26 at 1 kHz: 0.3 % velocity error at 300 Hz, 14 % for a
fast amplifier). So the stage forces at dt/2 and dt are moment-matched instead of sampled:
chosen so that RK4's increments of velocity (int F) and position (int (dt - tau) F) are
exact for that force shape; the force at tau = 0 (the sampled output) stays the true one.
See `stage_gains`. Linear: z[k+1] = Ad z[k] + Bd u[k] (linear.py), exact.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from microvib.plant_sim.core import dynamics as dyn
from microvib.plant_sim.core import sensors as sn


@njit(cache=True, inline="always")
def _endstops(dl, stroke, mask):
    for i in range(6):
        if dl[i] > stroke or dl[i] < -stroke:
            mask |= 1 << i
    return mask


class Mechanics(NamedTuple):
    """The nonlinear plant's parameter arrays, as dynamics.deriv takes them."""

    top: np.ndarray
    base: np.ndarray
    legp: np.ndarray
    body: np.ndarray
    com: np.ndarray
    inertia_o: np.ndarray
    springs: np.ndarray
    cmodal: np.ndarray
    mover: np.ndarray
    ainv: np.ndarray


class Amplifiers(NamedTuple):
    """The actuator stage: kf (6,) N/A, kf_nominal (1,) N/A, the RK4 stage gains g_half,
    g_full (6,) (`stage_gains`) and e_full = exp(-w_amp dt) (6,)."""

    kf: np.ndarray
    kf_nominal: np.ndarray
    g_half: np.ndarray
    g_full: np.ndarray
    e_full: np.ndarray


class Readout(NamedTuple):
    """The accelerometers: smat (C, 6) linear readout, dirs (C, 3) true sensing axes, quad
    (the quadratic readout terms), sens_v (C,) true V/(m/s^2), scal as in
    sensors.digitise, seed of the noise."""

    smat: np.ndarray
    dirs: np.ndarray
    quad: np.ndarray
    sens_v: np.ndarray
    scal: np.ndarray
    seed: int


class Work(NamedTuple):
    """Scratch of the nonlinear kernel (separate 1-D arrays: no views per tick): rot, jac,
    dl, q, s3 for dynamics.deriv; k1-k4, the trial state xt (12,); the stage forces at
    tau = 0, dt/2, dt (6,)."""

    rot: np.ndarray
    jac: np.ndarray
    dl: np.ndarray
    q: np.ndarray
    s3: np.ndarray
    k1: np.ndarray
    k2: np.ndarray
    k3: np.ndarray
    k4: np.ndarray
    xt: np.ndarray
    f0: np.ndarray
    fh: np.ndarray
    f1: np.ndarray


class Outputs(NamedTuple):
    """Per-tick outputs (>= n rows): accel (6,) [a_O, alpha] in base axes, accel_platform
    (6,) the same in platform axes (R^T a_O, R^T alpha: what the sensors see), force_applied
    (6,) N, volts (C,) V."""

    accel: np.ndarray
    accel_platform: np.ndarray
    force_applied: np.ndarray
    volts: np.ndarray


class LinearArrays(NamedTuple):
    """The linear plant: z' = ad z + bd u (18 states), acc = cacc z; kf (6,) N/A; jac (6, 6)
    at home (leg extension = jac q); stroke_m; gmat (C, 3) the gravity readout."""

    ad: np.ndarray
    bd: np.ndarray
    cacc: np.ndarray
    kf: np.ndarray
    jac: np.ndarray
    stroke_m: float
    gmat: np.ndarray


@njit(cache=True, error_model="numpy")
def nonlinear_block(x, cur, dem, n, k0, mech, amps, readout, work, out):
    """Advance n ticks of the nonlinear plant; returns the end-stop leg bitmask.

    x (12,) state and cur (6,) coil currents A, updated in place; dem (>= n, 6) force
    demand N; mech Mechanics, amps Amplifiers, readout Readout, work Work, out Outputs.
    """
    top, base, legp, body, com, inertia_o, springs, cmodal, mover, ainv = mech
    kf, kf_nom, g_half, g_full, e_full = amps
    smat, dirs, dr, sens_v, scal, seed = readout
    rot, jac, dl, q, s3, k1, k2, k3, k4, xt, f0, fh, f1 = work
    acc_out, accp_out, fapp_out, volts_out = out
    h = 1.0 / 5000.0
    mask = 0
    for t in range(n):
        for i in range(6):
            ic = dem[t, i] / kf_nom[0]
            c0 = cur[i]
            f0[i] = kf[i] * c0
            fh[i] = kf[i] * (ic + (c0 - ic) * g_half[i])
            f1[i] = kf[i] * (ic + (c0 - ic) * g_full[i])
            cur[i] = ic + (c0 - ic) * e_full[i]
        dyn.deriv(x, f0, top, base, legp, body, com, inertia_o, springs, cmodal, mover, ainv,
                  rot, jac, dl, q, s3, k1)
        for j in range(6):
            acc_out[t, j] = k1[6 + j]
            fapp_out[t, j] = f0[j]
        for j in range(3):  # rot (body -> base) is the one deriv just computed for x
            accp_out[t, j] = rot[0, j] * k1[6] + rot[1, j] * k1[7] + rot[2, j] * k1[8]
            accp_out[t, 3 + j] = rot[0, j] * k1[9] + rot[1, j] * k1[10] + rot[2, j] * k1[11]
        mask = _endstops(dl, body[3], mask)
        sn.reading_nonlinear(k1, x, rot, smat, dirs, dr, scal[3], volts_out, t)
        for j in range(12):
            xt[j] = x[j] + 0.5 * h * k1[j]
        dyn.deriv(xt, fh, top, base, legp, body, com, inertia_o, springs, cmodal, mover, ainv,
                  rot, jac, dl, q, s3, k2)
        for j in range(12):
            xt[j] = x[j] + 0.5 * h * k2[j]
        dyn.deriv(xt, fh, top, base, legp, body, com, inertia_o, springs, cmodal, mover, ainv,
                  rot, jac, dl, q, s3, k3)
        for j in range(12):
            xt[j] = x[j] + h * k3[j]
        dyn.deriv(xt, f1, top, base, legp, body, com, inertia_o, springs, cmodal, mover, ainv,
                  rot, jac, dl, q, s3, k4)
        for j in range(12):
            x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    sn.digitise_block(volts_out, n, sens_v, scal, seed, k0)
    return mask


@njit(cache=True, error_model="numpy")
def linear_block(z, dem, n, k0, lin, readout, zt, out):
    """Advance n ticks of the linear plant; returns the end-stop leg bitmask.

    z (18,) state, updated in place; dem (>= n, 6) force demand N; lin LinearArrays;
    readout Readout (its linear readout smat); zt (18,) scratch; out Outputs (the
    platform's accel is not written: the frames coincide).
    """
    ad, bd, cacc, kf, jac, stroke, gmat = lin
    smat, _dirs, _quad, sens, scal, seed = readout
    acc_out, _accp, fapp_out, volts_out = out
    nc = smat.shape[0]
    mask = 0
    for t in range(n):
        for j in range(6):
            s = 0.0
            for k in range(18):
                s += cacc[j, k] * z[k]
            acc_out[t, j] = s
            fapp_out[t, j] = kf[j] * z[12 + j]
            e = 0.0
            for k in range(6):
                e += jac[j, k] * z[k]
            if e > stroke or e < -stroke:
                mask |= 1 << j
        for c in range(nc):
            s = gmat[c, 0] * z[3] + gmat[c, 1] * z[4] + gmat[c, 2] * z[5]
            for k in range(6):
                s += smat[c, k] * acc_out[t, k]
            volts_out[t, c] = s
        for r in range(18):
            s = 0.0
            for k in range(18):
                s += ad[r, k] * z[k]
            for k in range(6):
                s += bd[r, k] * dem[t, k]
            zt[r] = s
        for r in range(18):
            z[r] = zt[r]
    sn.digitise_block(volts_out, n, sens, scal, seed, k0)
    return mask


@njit(cache=True, error_model="numpy")
def passthrough_block(dem, n, k0, gain, readout, out):
    """Trivial physics for pipeline benchmarks: acc = gain (6, 6) @ demand, no state."""
    smat, _dirs, _quad, sens, scal, seed = readout
    acc_out, _accp, fapp_out, volts_out = out
    nc = smat.shape[0]
    for t in range(n):
        for j in range(6):
            s = 0.0
            for k in range(6):
                s += gain[j, k] * dem[t, k]
            acc_out[t, j] = s
            fapp_out[t, j] = dem[t, j]
        for c in range(nc):
            s = 0.0
            for k in range(6):
                s += smat[c, k] * acc_out[t, k]
            volts_out[t, c] = s
    sn.digitise_block(volts_out, n, sens, scal, seed, k0)
    return 0


def stage_gains(w_amp_rad_s: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(g_half, g_full) (6,): RK4 stage forces c + b g at dt/2 and dt for a force
    c + b exp(-w tau), such that h/6 (F0 + 4 Fh + F1) = int_0^h F and
    h^2/6 (F0 + 2 Fh) = int_0^h (h - tau) F (F0 = c + b). g -> 1 as w -> 0."""
    lh = np.maximum(w_amp_rad_s * dt_s, 1e-12)
    i0 = -np.expm1(-lh) / lh             # int e^(-w tau) dtau / h
    i1 = (1.0 - i0) / lh                 # int (h - tau) e^(-w tau) dtau / h^2
    small = lh < 1e-6                    # series limits (no cancellation at tiny w h)
    i0 = np.where(small, 1.0 - lh / 2, i0)
    i1 = np.where(small, 0.5 - lh / 6, i1)
    return (6.0 * i1 - 1.0) / 2.0, 6.0 * i0 + 1.0 - 12.0 * i1


def work(rot: np.ndarray, jac: np.ndarray, dl: np.ndarray, q: np.ndarray,
         s3: np.ndarray) -> Work:
    """The nonlinear kernel's scratch around dynamics' own (rot, jac, dl, q, s3)."""
    return Work(rot, jac, dl, q, s3, *(np.zeros(12) for _ in range(5)),
                *(np.zeros(6) for _ in range(3)))
