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

import numpy as np
from numba import njit

from microvib.plant_sim.core import dynamics as dyn
from microvib.plant_sim.core import sensors as sn

Arr = np.ndarray  # the kernels' arrays (numba types them from the call, not from these hints)


@njit(cache=True, inline="always")
def _endstops(dl: Arr, stroke: float, mask: int) -> int:
    for i in range(6):
        if dl[i] > stroke or dl[i] < -stroke:
            mask |= 1 << i
    return mask


@njit(cache=True, error_model="numpy")
def nonlinear_block(x: Arr, cur: Arr, dem: Arr, n: int, mech: tuple[Arr, ...],
                    act: tuple[Arr, ...], sens: tuple[Arr, ...], sens_v: Arr, scal: Arr,
                    seed: int, k0: int, w: tuple[Arr, ...], sc: tuple[Arr, ...],
                    acc_out: Arr, accp_out: Arr, fapp_out: Arr, volts_out: Arr) -> int:
    """Advance n ticks of the nonlinear plant; returns the end-stop leg bitmask.

    x (12,) state and cur (6,) coil currents A, updated in place; dem (>= n, 6) force
    demand N; mech = (top, base, legp, body, com, inertia_o, springs, cmodal, mover, ainv) (see
    dynamics.deriv); act = (kf (6,), kf_nominal (1,), g_half (6,), g_full (6,), e_full (6,)):
    stage_gains and exp(-w_amp dt); sens = (pos, dirs, sens_v); scal as in sensors.digitise;
    w = (rot, jac, dl, q, s3); sc = scratch(C) (separate 1-D arrays: no views per tick).
    Outputs (>= n rows): acc_out (6,) [a_O, alpha] in base axes, accp_out (6,) the same in
    platform axes (R^T a_O, R^T alpha: what the platform's sensors see), fapp_out (6,) N,
    volts_out (C,) V.
    """
    top, base, legp, body, com, inertia_o, springs, cmodal, mover, ainv = mech
    kf, kf_nom, g_half, g_full, e_full = act
    rot, jac, dl, q, s3 = w
    k1, k2, k3, k4, xt, f0, fh, f1 = sc
    smat, dirs, dr = sens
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
def linear_block(z: Arr, dem: Arr, n: int, ad: Arr, bd: Arr, cacc: Arr, kf: Arr, jac: Arr,
                 stroke: float, smat: Arr, gmat: Arr, sens: Arr, scal: Arr, seed: int, k0: int,
                 zt: Arr, acc_out: Arr, fapp_out: Arr, volts_out: Arr) -> int:
    """Advance n ticks of the linear plant; returns the end-stop leg bitmask.

    z (18,) state, updated in place; dem (>= n, 6) force demand N; ad (18, 18), bd (18, 6),
    cacc (6, 18); kf (6,) N/A; jac (6, 6) at home (leg extension = jac q); smat (C, 6),
    gmat (C, 3) the linear readout; sens (C,) V/(m/s^2); zt (18,) scratch.
    """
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
def passthrough_block(dem: Arr, n: int, gain: Arr, smat: Arr, sens: Arr, scal: Arr, seed: int,
                      k0: int, acc_out: Arr, fapp_out: Arr, volts_out: Arr) -> int:
    """Trivial physics for pipeline benchmarks: acc = gain (6, 6) @ demand, no state."""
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


def scratch() -> tuple[np.ndarray, ...]:
    """The scratch arrays nonlinear_block needs: k1-k4, x_trial (12,), forces at tau = 0,
    dt/2, dt (6,)."""
    return (*(np.zeros(12) for _ in range(5)), *(np.zeros(6) for _ in range(3)))
