"""Linearisation at home, exact ZOH discretisation, and the model FRF.

Public interface:
- `linear_model(rig) -> LinearModel`: M, C, K, J at home and the state-space model of the
  whole chain (mechanics + first-order amplifiers), continuous and ZOH-discretised at the
  tick rate. M, C, K are the derivatives of the nonlinear model's generalized forces
  (core/dynamics.py) at home, so they contain exactly what the nonlinear plant contains:
  leg springs and dampers (or the rig's modal damping, exactly: a constant -C twist term),
  movers, unloading springs with their preload's tilt stiffness, gravity's tilt term, and
  any leg preload.
- `frf_model(rig, freqs_hz, continuous=False) -> (n_freq, 6, 6) complex`:
  H[f, i, j] = acceleration DOF i at O (m/s^2 for x, y, z; rad/s^2 for rx, ry, rz) per N of
  force command on leg j. By default this is what the emulated rig shows at the sample
  instants t_k = k / 5000 Hz: the ZOH-held command at tick k, the amplifier's first-order lag
  and the mechanics, sampled at the start of each tick (volts[k] depends on commands up to
  k - 1; against the continuous response that is the hold's half-tick delay), i.e.
  H(z) = C_acc (z I - Ad)^-1 Bd at z = exp(j 2 pi f dt). `continuous=True` gives the
  continuous-time H(j 2 pi f) of the same chain without ZOH or delay. The rig's per-leg
  spread is deterministic (seeded) and included; sensor noise never enters an FRF.

State z (18,) = [q (6): pose deviation m/rad, qd (6): twist m/s, rad/s, i (6): coil currents
A]; input u (6,) = force commands N (current command u / Kf_nominal); outputs: acc (6,) =
C_acc z, applied force (6,) N = C_force z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg

from microvib.plant_sim.core import dynamics as dyn
from microvib.plant_sim.core.params import PlantParams, plant_params
from microvib.plant_sim.core.rig import Rig

_H = 1e-6  # finite-difference step, m and rad (central differences: error ~ h^2)


@dataclass(frozen=True, eq=False)
class LinearModel:
    """The linear model at home. Shapes: m, c, k, jac, b_force (6, 6); a (18, 18), b (18, 6);
    ad, bd the ZOH discretisation at dt_s; c_acc, c_force (6, 18). See the module docstring.

    M qdd + C qd + K q = J^T (Kf i): b_force = J^T diag(Kf) maps coil currents to forces.
    """

    m: np.ndarray
    c: np.ndarray
    k: np.ndarray
    jac: np.ndarray
    b_force: np.ndarray
    a: np.ndarray
    b: np.ndarray
    ad: np.ndarray
    bd: np.ndarray
    c_acc: np.ndarray
    c_force: np.ndarray
    dt_s: float
    params: PlantParams


def _q_at(p: PlantParams, x: np.ndarray, f_act: np.ndarray) -> np.ndarray:
    w = dyn.Work()
    q = np.zeros(6)
    dyn.generalized_force(x, f_act, *dyn.kernel_args(p), w.rot, w.jac, w.dl, q)
    return q


def mck(p: PlantParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(M, C, K, J) at home from the nonlinear model by central differences."""
    x0 = np.zeros(12)
    f0 = np.zeros(6)
    k = np.zeros((6, 6))
    c = np.zeros((6, 6))
    for j in range(6):
        dx = np.zeros(12)
        dx[j] = _H
        k[:, j] = -(_q_at(p, x0 + dx, f0) - _q_at(p, x0 - dx, f0)) / (2 * _H)
        dv = np.zeros(12)
        dv[6 + j] = _H
        c[:, j] = -(_q_at(p, x0 + dv, f0) - _q_at(p, x0 - dv, f0)) / (2 * _H)
    w = dyn.Work()
    q = np.zeros(6)
    dyn.generalized_force(x0, f0, *dyn.kernel_args(p), w.rot, w.jac, w.dl, q)
    # A conservative system's K is symmetric at equilibrium; the residue is rounding.
    return dyn.mass_at(p, x0), 0.5 * (c + c.T), 0.5 * (k + k.T), w.jac.copy()


def _zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a
    big[:n, n:] = b
    e = scipy.linalg.expm(big * dt)
    return e[:n, :n], e[:n, n:]


def linear_model_from_params(p: PlantParams) -> LinearModel:
    """The LinearModel of numeric parameters `p` (see linear_model)."""
    m, c, k, jac = mck(p)
    b_force = jac.T * p.kf_n_a[None, :]
    minv = np.linalg.inv(m)
    a = np.zeros((18, 18))
    a[0:6, 6:12] = np.eye(6)
    a[6:12, 0:6] = -minv @ k
    a[6:12, 6:12] = -minv @ c
    a[6:12, 12:18] = minv @ b_force
    a[12:18, 12:18] = -np.diag(p.amp_w_rad_s)
    b = np.zeros((18, 6))
    b[12:18, :] = np.diag(p.amp_w_rad_s) / p.kf_nominal_n_a
    ad, bd = _zoh(a, b, p.dt_s)
    c_force = np.zeros((6, 18))
    c_force[:, 12:18] = np.diag(p.kf_n_a)
    return LinearModel(m=m, c=c, k=k, jac=jac, b_force=b_force, a=a, b=b, ad=ad, bd=bd,
                       c_acc=a[6:12, :].copy(), c_force=c_force, dt_s=p.dt_s, params=p)


def linear_model(rig: Rig) -> LinearModel:
    """The linearisation of `rig` at home (see the module docstring)."""
    return linear_model_from_params(plant_params(rig))


def frf_of(model: LinearModel, freqs_hz: npt.ArrayLike, continuous: bool = False
           ) -> np.ndarray:
    """H (n_freq, 6, 6) complex of a LinearModel; see frf_model."""
    f = np.atleast_1d(np.asarray(freqs_hz, float))
    out = np.empty((f.size, 6, 6), complex)
    eye = np.eye(18)
    for n, fn in enumerate(f):
        if continuous:
            s = 2j * np.pi * fn
            out[n] = model.c_acc @ np.linalg.solve(s * eye - model.a, model.b)
        else:
            z = np.exp(2j * np.pi * fn * model.dt_s)
            out[n] = model.c_acc @ np.linalg.solve(z * eye - model.ad, model.bd)
    return out


def frf_model(rig: Rig, freqs_hz: npt.ArrayLike, continuous: bool = False) -> np.ndarray:
    """The model FRF of `rig`, (n_freq, 6, 6) complex, DOF i at O per N on leg j.

    Discrete-time (what the emulated rig shows at the sample instants) unless `continuous`.
    """
    return frf_of(linear_model(rig), freqs_hz, continuous)
