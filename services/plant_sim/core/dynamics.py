"""The nonlinear rigid-body model (the paper's eq. 6-8, errata fixed), compiled with numba.

State x (12,) = [p (3) m, angles (3) rad, v_O (3) m/s, omega (3) rad/s]: O's position and
XYZ Euler angles (see kinematics.py), O's velocity and the angular velocity, both in base
axes. Newton-Euler about the moving point O with the COM offset r_c = R p_c:

    [m E, -m [r_c]x; m [r_c]x, R I_O R^T] [a_O; alpha] + [m w x (w x r_c); w x (I_O w)]
        + sum_i m_a,i J_i^T (J_i xdd + Jdot_i xd)  =  J^T (F_act + f0 - k dl - c l_dot)
        + gravity wrench + unloading-spring wrench

with J row i = [u_i, r_a,i x u_i]. Corrections against the paper: the centripetal term uses
the vector p_c (erratum 3), the inertia is about O (erratum 2), angle rates map through the
Euler-rate matrix, gravity and the unloading springs (vertical force P_j - k_s dz_j at their
attachment points) are in, and the actuator movers are a mass m_a moving along each leg
(kinetic energy m_a l_dot^2 / 2, so M gains m_a J^T J and the velocity term
m_a Jdot xd; erratum 5). End stops: beyond +/- stroke a contact of stiffness k_es acts.

All functions write into preallocated arrays (no allocation per call). `Work` bundles the
scratch arrays one caller needs.
"""

from __future__ import annotations

import numpy as np
from microvib.plant_sim.core.params import PlantParams
from numba import njit


class Work:
    """Scratch arrays for the kernels (one per caller; never shared between threads)."""

    def __init__(self) -> None:
        self.rot = np.zeros((3, 3))
        self.jac = np.zeros((6, 6))
        self.mass = np.zeros((6, 6))
        self.q = np.zeros(6)
        self.dl = np.zeros(6)


@njit(cache=True)
def rotation(th: np.ndarray, rot: np.ndarray) -> None:
    """rot (3, 3) <- Rz(th[2]) Ry(th[1]) Rx(th[0])."""
    cx, sx = np.cos(th[0]), np.sin(th[0])
    cy, sy = np.cos(th[1]), np.sin(th[1])
    cz, sz = np.cos(th[2]), np.sin(th[2])
    rot[0, 0] = cz * cy
    rot[0, 1] = cz * sy * sx - sz * cx
    rot[0, 2] = cz * sy * cx + sz * sx
    rot[1, 0] = sz * cy
    rot[1, 1] = sz * sy * sx + cz * cx
    rot[1, 2] = sz * sy * cx - cz * sx
    rot[2, 0] = -sy
    rot[2, 1] = cy * sx
    rot[2, 2] = cy * cx


@njit(cache=True)
def _leg_force(i, x, f_act, top, base, legp, body, rot, jac, dl):
    """Axial force (N) leg i exerts on the platform; fills jac[i] and dl[i] (extension, m)."""
    ra0 = rot[0, 0] * top[i, 0] + rot[0, 1] * top[i, 1] + rot[0, 2] * top[i, 2]
    ra1 = rot[1, 0] * top[i, 0] + rot[1, 1] * top[i, 1] + rot[1, 2] * top[i, 2]
    ra2 = rot[2, 0] * top[i, 0] + rot[2, 1] * top[i, 1] + rot[2, 2] * top[i, 2]
    e0 = x[0] + ra0 - base[i, 0]
    e1 = x[1] + ra1 - base[i, 1]
    e2 = x[2] + ra2 - base[i, 2]
    length = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    u0, u1, u2 = e0 / length, e1 / length, e2 / length
    jac[i, 0], jac[i, 1], jac[i, 2] = u0, u1, u2
    jac[i, 3] = ra1 * u2 - ra2 * u1
    jac[i, 4] = ra2 * u0 - ra0 * u2
    jac[i, 5] = ra0 * u1 - ra1 * u0
    w0, w1, w2 = x[9], x[10], x[11]
    wr0, wr1, wr2 = w1 * ra2 - w2 * ra1, w2 * ra0 - w0 * ra2, w0 * ra1 - w1 * ra0
    va0, va1, va2 = x[6] + wr0, x[7] + wr1, x[8] + wr2
    ldot = u0 * va0 + u1 * va1 + u2 * va2
    f = f_act[i] + legp[i, 4] - legp[i, 2] * ldot
    d = length - legp[i, 0]
    dl[i] = d
    f -= legp[i, 1] * d
    stroke = body[3]
    if d > stroke:
        f -= body[2] * (d - stroke)
    elif d < -stroke:
        f -= body[2] * (d + stroke)
    ma = legp[i, 3]
    if ma != 0.0:
        wwr0 = w1 * wr2 - w2 * wr1
        wwr1 = w2 * wr0 - w0 * wr2
        wwr2 = w0 * wr1 - w1 * wr0
        vv = va0 * va0 + va1 * va1 + va2 * va2
        jdot = (vv - ldot * ldot) / length + u0 * wwr0 + u1 * wwr1 + u2 * wwr2
        f -= ma * jdot
    return f


@njit(cache=True)
def generalized_force(x, f_act, top, base, legp, body, com, inertia_o, springs,
                      rot, jac, dl, q):
    """q (6,) <- all generalized forces minus velocity-product terms, at state x (12,).

    f_act (6,): actuator forces N. Also fills rot (3, 3), jac (6, 6) (the Jacobian at x) and
    dl (6,) (leg extensions, m). q = [force N, moment about O N m], base axes.
    """
    rotation(x[3:6], rot)
    for j in range(6):
        q[j] = 0.0
    for i in range(6):
        f = _leg_force(i, x, f_act, top, base, legp, body, rot, jac, dl)
        for j in range(6):
            q[j] += jac[i, j] * f
    m, g = body[0], body[1]
    rc0 = rot[0, 0] * com[0] + rot[0, 1] * com[1] + rot[0, 2] * com[2]
    rc1 = rot[1, 0] * com[0] + rot[1, 1] * com[1] + rot[1, 2] * com[2]
    rc2 = rot[2, 0] * com[0] + rot[2, 1] * com[1] + rot[2, 2] * com[2]
    q[2] -= m * g
    q[3] -= m * g * rc1
    q[4] += m * g * rc0
    for s in range(springs.shape[0]):
        rs0 = rot[0, 0] * springs[s, 0] + rot[0, 1] * springs[s, 1] + rot[0, 2] * springs[s, 2]
        rs1 = rot[1, 0] * springs[s, 0] + rot[1, 1] * springs[s, 1] + rot[1, 2] * springs[s, 2]
        rs2 = rot[2, 0] * springs[s, 0] + rot[2, 1] * springs[s, 1] + rot[2, 2] * springs[s, 2]
        t = springs[s, 4] - springs[s, 3] * (x[2] + rs2 - springs[s, 5])
        q[2] += t
        q[3] += rs1 * t
        q[4] -= rs0 * t
    # velocity-product terms: m w x (w x r_c) and w x (I_O,base w)
    w0, w1, w2 = x[9], x[10], x[11]
    c0, c1, c2 = w1 * rc2 - w2 * rc1, w2 * rc0 - w0 * rc2, w0 * rc1 - w1 * rc0
    q[0] -= m * (w1 * c2 - w2 * c1)
    q[1] -= m * (w2 * c0 - w0 * c2)
    q[2] -= m * (w0 * c1 - w1 * c0)
    # I_O,base w = R I_O R^T w
    b0 = rot[0, 0] * w0 + rot[1, 0] * w1 + rot[2, 0] * w2
    b1 = rot[0, 1] * w0 + rot[1, 1] * w1 + rot[2, 1] * w2
    b2 = rot[0, 2] * w0 + rot[1, 2] * w1 + rot[2, 2] * w2
    h0 = inertia_o[0, 0] * b0 + inertia_o[0, 1] * b1 + inertia_o[0, 2] * b2
    h1 = inertia_o[1, 0] * b0 + inertia_o[1, 1] * b1 + inertia_o[1, 2] * b2
    h2 = inertia_o[2, 0] * b0 + inertia_o[2, 1] * b1 + inertia_o[2, 2] * b2
    i0 = rot[0, 0] * h0 + rot[0, 1] * h1 + rot[0, 2] * h2
    i1 = rot[1, 0] * h0 + rot[1, 1] * h1 + rot[1, 2] * h2
    i2 = rot[2, 0] * h0 + rot[2, 1] * h1 + rot[2, 2] * h2
    q[3] -= w1 * i2 - w2 * i1
    q[4] -= w2 * i0 - w0 * i2
    q[5] -= w0 * i1 - w1 * i0


@njit(cache=True)
def mass_matrix(rot, jac, legp, body, com, inertia_o, mass):
    """mass (6, 6) <- M(x) for the rotation rot and Jacobian jac filled at state x."""
    m = body[0]
    rc0 = rot[0, 0] * com[0] + rot[0, 1] * com[1] + rot[0, 2] * com[2]
    rc1 = rot[1, 0] * com[0] + rot[1, 1] * com[1] + rot[1, 2] * com[2]
    rc2 = rot[2, 0] * com[0] + rot[2, 1] * com[1] + rot[2, 2] * com[2]
    for a in range(6):
        for b in range(6):
            mass[a, b] = 0.0
    for a in range(3):
        mass[a, a] = m
    # -m [r_c]x top right, m [r_c]x bottom left
    mass[0, 4], mass[0, 5] = m * rc2, -m * rc1
    mass[1, 3], mass[1, 5] = -m * rc2, m * rc0
    mass[2, 3], mass[2, 4] = m * rc1, -m * rc0
    for a in range(3):
        for b in range(3):
            mass[3 + b, a] = mass[a, 3 + b]
    for a in range(3):
        for b in range(3):
            acc = 0.0
            for c in range(3):
                for d in range(3):
                    acc += rot[a, c] * inertia_o[c, d] * rot[b, d]
            mass[3 + a, 3 + b] = acc
    for i in range(6):
        ma = legp[i, 3]
        if ma != 0.0:
            for a in range(6):
                for b in range(6):
                    mass[a, b] += ma * jac[i, a] * jac[i, b]


@njit(cache=True)
def solve_spd(mass, rhs, out):
    """out (6,) <- mass^-1 rhs by an in-place Cholesky of mass (6, 6; overwritten)."""
    n = 6
    for j in range(n):
        s = mass[j, j]
        for k in range(j):
            s -= mass[j, k] * mass[j, k]
        d = np.sqrt(s)
        mass[j, j] = d
        for i in range(j + 1, n):
            s = mass[i, j]
            for k in range(j):
                s -= mass[i, k] * mass[j, k]
            mass[i, j] = s / d
    for i in range(n):
        s = rhs[i]
        for k in range(i):
            s -= mass[i, k] * out[k]
        out[i] = s / mass[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= mass[k, i] * out[k]
        out[i] = s / mass[i, i]


@njit(cache=True)
def deriv(x, f_act, top, base, legp, body, com, inertia_o, springs,
          rot, jac, dl, q, mass, xdot):
    """xdot (12,) <- dx/dt at state x with actuator forces f_act (6,) N.

    xdot[6:12] is [a_O, alpha] (m/s^2, rad/s^2); rot, jac, dl are left filled at x.
    """
    generalized_force(x, f_act, top, base, legp, body, com, inertia_o, springs,
                      rot, jac, dl, q)
    mass_matrix(rot, jac, legp, body, com, inertia_o, mass)
    solve_spd(mass, q, xdot[6:12])
    w0, w1, w2 = x[9], x[10], x[11]
    cy, sy = np.cos(x[4]), np.sin(x[4])
    cz, sz = np.cos(x[5]), np.sin(x[5])
    xdot[0], xdot[1], xdot[2] = x[6], x[7], x[8]
    rxd = (cz * w0 + sz * w1) / cy
    xdot[3] = rxd
    xdot[4] = -sz * w0 + cz * w1
    xdot[5] = w2 + sy * rxd


def kernel_args(p: PlantParams) -> tuple[np.ndarray, ...]:
    """The parameter arrays in the order `deriv` and friends take them after (x, f_act)."""
    return (p.top_m, p.base_m, p.legp, p.body, p.com_m, p.inertia_o, p.springs)


def energy_j(p: PlantParams, x: np.ndarray) -> float:
    """Total mechanical energy (J) at state x (12,): kinetic (body + movers) + potential
    (leg springs, leg preload, end stops, gravity, unloading springs); 0 at rest at home."""
    from microvib.plant_sim.core import kinematics as kin

    rot = kin.rotation_matrix(x[3:6])
    length, u, r_a = kin.legs(p.top_m, p.base_m, x[:6])
    jac = np.hstack([u, np.cross(r_a, u)])
    w = Work()
    mass_matrix(rot, np.zeros((6, 6)), p.legp * np.array([1, 1, 1, 0, 1.0]), p.body,
                p.com_m, p.inertia_o, w.mass)
    twist = x[6:12]
    ldot = jac @ twist
    kin_e = 0.5 * twist @ w.mass @ twist + 0.5 * np.sum(p.legp[:, 3] * ldot**2)
    d = length - p.legp[:, 0]
    over = np.maximum(np.abs(d) - p.body[3], 0.0)
    pot = np.sum(0.5 * p.legp[:, 1] * d**2 - p.legp[:, 4] * d + 0.5 * p.body[2] * over**2)
    pot += p.body[0] * p.body[1] * (x[2] + (rot @ p.com_m)[2] - p.com_m[2])
    dz = x[2] + (p.springs[:, :3] @ rot.T)[:, 2] - p.springs[:, 5]
    pot += np.sum(-p.springs[:, 4] * dz + 0.5 * p.springs[:, 3] * dz**2)
    return float(kin_e + pot)
