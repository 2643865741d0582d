"""The nonlinear rigid-body model (the paper's eq. 6-8, errata fixed), compiled with numba.

State x (12,) = [p (3) m, angles (3) rad, v_O (3) m/s, omega (3) rad/s]: O's position and
XYZ Euler angles (see kinematics.py), O's velocity and the angular velocity, both in base
axes. Newton-Euler about the moving point O with the COM offset r_c = R p_c:

    ([m E, -m [r_c]x; m [r_c]x, R I_O R^T] + M_a) [a_O; alpha]
        + [m w x (w x r_c); w x (R I_O R^T w)]
        =  J^T (F_act + f0 - k dl - c l_dot) + gravity wrench + unloading-spring wrench
           - C_modal [v_O; w]

with J row i = [u_i, r_a,i x u_i]. Corrections against the paper: the centripetal term uses
the vector p_c (erratum 3), the inertia is about O (erratum 2), angle rates map through the
Euler-rate matrix, gravity and the unloading springs (vertical force P_j - k_s dz_j at their
attachment points) are in, and the actuator movers are a mass m_a moving along each leg
(kinetic energy m_a l_dot^2 / 2, so M gains m_a J^T J and the velocity term
m_a Jdot xd; erratum 5). End stops: beyond +/- stroke a contact of stiffness k_es acts.
C_modal (6, 6, PlantParams.c_modal) is a rig's stated modal damping, a constant viscous
generalised force on the twist about O (zero when the leg dampers c carry the damping).

All functions write into preallocated arrays (no allocation per call). `Work` bundles the
scratch arrays one caller needs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from microvib.plant_sim.core.params import PlantParams

Arr = np.ndarray  # the kernels' arrays (numba types them from the call, not from these hints)


class Work:
    """Scratch arrays for the kernels (one per caller; never shared between threads)."""

    def __init__(self) -> None:
        self.rot = np.zeros((3, 3))
        self.jac = np.zeros((6, 6))
        self.mass = np.zeros((6, 6))
        self.q = np.zeros(6)
        self.dl = np.zeros(6)


@njit(cache=True, inline="always", error_model="numpy")
def rotation(th: np.ndarray, rot: np.ndarray) -> tuple[float, float, float, float]:
    """rot (3, 3) <- Rz(th[2]) Ry(th[1]) Rx(th[0]); returns (cos, sin) of th[1] and th[2]."""
    return rotation_of(th[0], th[1], th[2], rot)


_SMALL_RAD = 0.01


@njit(cache=True, inline="always", error_model="numpy")
def cos_sin(a: float) -> tuple[float, float]:
    """(cos a, sin a). Below 0.01 rad (micro-vibration) by Taylor series to a^8 / a^9,
    whose truncation (< 3e-24) is below double precision (measured: within 1 ulp); else
    libm. Saves a few percent of the nonlinear tick (12 sin/cos per RK4 stage)."""
    if abs(a) < _SMALL_RAD:
        a2 = a * a
        c = 1.0 - a2 * (0.5 - a2 * (1.0 / 24 - a2 * (1.0 / 720 - a2 * (1.0 / 40320))))
        s = a * (1.0 - a2 * (1.0 / 6 - a2 * (1.0 / 120 - a2 * (1.0 / 5040 - a2 / 362880))))
        return c, s
    return np.cos(a), np.sin(a)


@njit(cache=True, inline="always", error_model="numpy")
def rotation_of(ax: float, ay: float, az: float, rot: np.ndarray
                ) -> tuple[float, float, float, float]:
    """rot (3, 3) <- Rz(az) Ry(ay) Rx(ax); returns (cos ay, sin ay, cos az, sin az)."""
    cx, sx = cos_sin(ax)
    cy, sy = cos_sin(ay)
    cz, sz = cos_sin(az)
    rot[0, 0] = cz * cy
    rot[0, 1] = cz * sy * sx - sz * cx
    rot[0, 2] = cz * sy * cx + sz * sx
    rot[1, 0] = sz * cy
    rot[1, 1] = sz * sy * sx + cz * cx
    rot[1, 2] = sz * sy * cx - cz * sx
    rot[2, 0] = -sy
    rot[2, 1] = cy * sx
    rot[2, 2] = cy * cx
    return cy, sy, cz, sz


@njit(cache=True, inline="always", error_model="numpy")
def forces_at(x: Arr, f_act: Arr, top: Arr, base: Arr, legp: Arr, body: Arr, com: Arr,
              inertia_o: Arr, springs: Arr, cmodal: Arr, rot: Arr, jac: Arr, dl: Arr, q: Arr
              ) -> None:
    """q (6,) <- all generalized forces minus velocity-product terms, at state x (12,) whose
    rotation rot (3, 3) is already filled. Fills jac (6, 6) and dl (6,); see
    generalized_force."""
    r00, r01, r02 = rot[0, 0], rot[0, 1], rot[0, 2]
    r10, r11, r12 = rot[1, 0], rot[1, 1], rot[1, 2]
    r20, r21, r22 = rot[2, 0], rot[2, 1], rot[2, 2]
    px, py, pz = x[0], x[1], x[2]
    vx, vy, vz = x[6], x[7], x[8]
    w0, w1, w2 = x[9], x[10], x[11]
    m, g, k_es, stroke = body[0], body[1], body[2], body[3]
    q0 = q1 = q2 = q3 = q4 = q5 = 0.0
    for i in range(6):
        t0, t1, t2 = top[i, 0], top[i, 1], top[i, 2]
        ra0 = r00 * t0 + r01 * t1 + r02 * t2
        ra1 = r10 * t0 + r11 * t1 + r12 * t2
        ra2 = r20 * t0 + r21 * t1 + r22 * t2
        e0 = px + ra0 - base[i, 0]
        e1 = py + ra1 - base[i, 1]
        e2 = pz + ra2 - base[i, 2]
        length = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        inv = 1.0 / length
        u0, u1, u2 = e0 * inv, e1 * inv, e2 * inv
        j3 = ra1 * u2 - ra2 * u1
        j4 = ra2 * u0 - ra0 * u2
        j5 = ra0 * u1 - ra1 * u0
        wr0, wr1, wr2 = w1 * ra2 - w2 * ra1, w2 * ra0 - w0 * ra2, w0 * ra1 - w1 * ra0
        va0, va1, va2 = vx + wr0, vy + wr1, vz + wr2
        ldot = u0 * va0 + u1 * va1 + u2 * va2
        d = length - legp[i, 0]
        f = f_act[i] + legp[i, 4] - legp[i, 2] * ldot - legp[i, 1] * d
        if d > stroke:
            f -= k_es * (d - stroke)
        elif d < -stroke:
            f -= k_es * (d + stroke)
        q0 += u0 * f
        q1 += u1 * f
        q2 += u2 * f
        q3 += j3 * f
        q4 += j4 * f
        q5 += j5 * f
        jac[i, 0], jac[i, 1], jac[i, 2] = u0, u1, u2
        jac[i, 3], jac[i, 4], jac[i, 5] = j3, j4, j5
        dl[i] = d
    cx, cy, cz = com[0], com[1], com[2]
    rc0 = r00 * cx + r01 * cy + r02 * cz
    rc1 = r10 * cx + r11 * cy + r12 * cz
    rc2 = r20 * cx + r21 * cy + r22 * cz
    q2 -= m * g
    q3 -= m * g * rc1
    q4 += m * g * rc0
    for s in range(springs.shape[0]):
        sx, sy, sz = springs[s, 0], springs[s, 1], springs[s, 2]
        rs0 = r00 * sx + r01 * sy + r02 * sz
        rs1 = r10 * sx + r11 * sy + r12 * sz
        rs2 = r20 * sx + r21 * sy + r22 * sz
        t = springs[s, 4] - springs[s, 3] * (pz + rs2 - springs[s, 5])
        q2 += t
        q3 += rs1 * t
        q4 -= rs0 * t
    # velocity-product terms: m w x (w x r_c) and w x (I_O,base w), I_O,base = R I_O R^T
    c0, c1, c2 = w1 * rc2 - w2 * rc1, w2 * rc0 - w0 * rc2, w0 * rc1 - w1 * rc0
    q0 -= m * (w1 * c2 - w2 * c1)
    q1 -= m * (w2 * c0 - w0 * c2)
    q2 -= m * (w0 * c1 - w1 * c0)
    b0 = r00 * w0 + r10 * w1 + r20 * w2
    b1 = r01 * w0 + r11 * w1 + r21 * w2
    b2 = r02 * w0 + r12 * w1 + r22 * w2
    h0 = inertia_o[0, 0] * b0 + inertia_o[0, 1] * b1 + inertia_o[0, 2] * b2
    h1 = inertia_o[1, 0] * b0 + inertia_o[1, 1] * b1 + inertia_o[1, 2] * b2
    h2 = inertia_o[2, 0] * b0 + inertia_o[2, 1] * b1 + inertia_o[2, 2] * b2
    i0 = r00 * h0 + r01 * h1 + r02 * h2
    i1 = r10 * h0 + r11 * h1 + r12 * h2
    i2 = r20 * h0 + r21 * h1 + r22 * h2
    q[0], q[1], q[2] = q0, q1, q2
    q[3] = q3 - (w1 * i2 - w2 * i1)
    q[4] = q4 - (w2 * i0 - w0 * i2)
    q[5] = q5 - (w0 * i1 - w1 * i0)
    for a in range(6):  # modal damping: -C_modal [v_O; w]
        q[a] -= (cmodal[a, 0] * vx + cmodal[a, 1] * vy + cmodal[a, 2] * vz
                 + cmodal[a, 3] * w0 + cmodal[a, 4] * w1 + cmodal[a, 5] * w2)


@njit(cache=True, error_model="numpy")
def generalized_force(x: Arr, f_act: Arr, top: Arr, base: Arr, legp: Arr, body: Arr,
                      com: Arr, inertia_o: Arr, springs: Arr, cmodal: Arr, rot: Arr, jac: Arr,
                      dl: Arr, q: Arr) -> None:
    """q (6,) <- all generalized forces minus velocity-product terms, at state x (12,).

    f_act (6,): actuator forces N; cmodal (6, 6) modal damping about O (may be zeros).
    Also fills rot (3, 3), jac (6, 6) (the Jacobian at x) and
    dl (6,) (leg extensions, m). q = [force N, moment about O N m], base axes.
    """
    rotation(x[3:6], rot)
    forces_at(x, f_act, top, base, legp, body, com, inertia_o, springs, cmodal, rot, jac, dl,
              q)


@njit(cache=True, inline="always", error_model="numpy")
def mass_matrix(rot: Arr, mover: Arr, body: Arr, com: Arr, inertia_o: Arr, mass: Arr) -> None:
    """mass (6, 6) <- M(x) (lower triangle and diagonal only)
    for the rotation rot at state x; mover (6, 6) is M_a."""
    m = body[0]
    rc0 = rot[0, 0] * com[0] + rot[0, 1] * com[1] + rot[0, 2] * com[2]
    rc1 = rot[1, 0] * com[0] + rot[1, 1] * com[1] + rot[1, 2] * com[2]
    rc2 = rot[2, 0] * com[0] + rot[2, 1] * com[1] + rot[2, 2] * com[2]
    for a in range(6):
        for b in range(a + 1):
            mass[a, b] = mover[a, b]
    mass[0, 0] += m
    mass[1, 1] += m
    mass[2, 2] += m
    # bottom-left block m [r_c]x
    mass[3, 1] -= m * rc2
    mass[3, 2] += m * rc1
    mass[4, 0] += m * rc2
    mass[4, 2] -= m * rc0
    mass[5, 0] -= m * rc1
    mass[5, 1] += m * rc0
    # R I_O R^T, lower triangle
    for a in range(3):
        t0 = rot[a, 0] * inertia_o[0, 0] + rot[a, 1] * inertia_o[1, 0] + rot[a, 2] * inertia_o[2, 0]
        t1 = rot[a, 0] * inertia_o[0, 1] + rot[a, 1] * inertia_o[1, 1] + rot[a, 2] * inertia_o[2, 1]
        t2 = rot[a, 0] * inertia_o[0, 2] + rot[a, 1] * inertia_o[1, 2] + rot[a, 2] * inertia_o[2, 2]
        for b in range(a + 1):
            mass[3 + a, 3 + b] += t0 * rot[b, 0] + t1 * rot[b, 1] + t2 * rot[b, 2]


@njit(cache=True, inline="always", error_model="numpy")
def solve_mass(rot: Arr, mover: Arr, ainv: Arr, body: Arr, com: Arr, inertia_o: Arr, q: Arr,
               s3: Arr, out: Arr) -> None:
    """out[6:12] <- M(x)^-1 q by block elimination, M = [A, B; B^T, D]: A = m E + M_a,tt is
    constant (ainv (3, 3) = A^-1, precomputed), B = -m [r_c]x + M_a,tr, D = R I_O R^T +
    M_a,rr; Schur complement S = D - B^T A^-1 B solved by cofactors. s3 (6, 6) scratch.
    One division per call instead of a 6x6 Cholesky's dependent chain of twelve."""
    m = body[0]
    rc0 = rot[0, 0] * com[0] + rot[0, 1] * com[1] + rot[0, 2] * com[2]
    rc1 = rot[1, 0] * com[0] + rot[1, 1] * com[1] + rot[1, 2] * com[2]
    rc2 = rot[2, 0] * com[0] + rot[2, 1] * com[1] + rot[2, 2] * com[2]
    # B (rows a, cols b) into s3[0:3, 0:3]
    for a in range(3):
        for b in range(3):
            s3[a, b] = mover[a, 3 + b]
    s3[0, 1] += m * rc2
    s3[0, 2] -= m * rc1
    s3[1, 0] -= m * rc2
    s3[1, 2] += m * rc0
    s3[2, 0] += m * rc1
    s3[2, 1] -= m * rc0
    # G = A^-1 B into s3[3:6, 0:3]
    for a in range(3):
        for b in range(3):
            s3[3 + a, b] = ainv[a, 0] * s3[0, b] + ainv[a, 1] * s3[1, b] + ainv[a, 2] * s3[2, b]
    # S = R I_O R^T + M_a,rr - B^T G into s3[0:3, 3:6]
    for a in range(3):
        t0 = rot[a, 0] * inertia_o[0, 0] + rot[a, 1] * inertia_o[1, 0] + rot[a, 2] * inertia_o[2, 0]
        t1 = rot[a, 0] * inertia_o[0, 1] + rot[a, 1] * inertia_o[1, 1] + rot[a, 2] * inertia_o[2, 1]
        t2 = rot[a, 0] * inertia_o[0, 2] + rot[a, 1] * inertia_o[1, 2] + rot[a, 2] * inertia_o[2, 2]
        for b in range(3):
            s3[a, 3 + b] = (t0 * rot[b, 0] + t1 * rot[b, 1] + t2 * rot[b, 2] + mover[3 + a, 3 + b]
                            - s3[0, a] * s3[3, b] - s3[1, a] * s3[4, b] - s3[2, a] * s3[5, b])
    # y = A^-1 q_t; r = q_r - B^T y
    y0 = ainv[0, 0] * q[0] + ainv[0, 1] * q[1] + ainv[0, 2] * q[2]
    y1 = ainv[1, 0] * q[0] + ainv[1, 1] * q[1] + ainv[1, 2] * q[2]
    y2 = ainv[2, 0] * q[0] + ainv[2, 1] * q[1] + ainv[2, 2] * q[2]
    r0 = q[3] - s3[0, 0] * y0 - s3[1, 0] * y1 - s3[2, 0] * y2
    r1 = q[4] - s3[0, 1] * y0 - s3[1, 1] * y1 - s3[2, 1] * y2
    r2 = q[5] - s3[0, 2] * y0 - s3[1, 2] * y1 - s3[2, 2] * y2
    # alpha = S^-1 r (cofactors)
    a00, a01, a02 = s3[0, 3], s3[0, 4], s3[0, 5]
    a10, a11, a12 = s3[1, 3], s3[1, 4], s3[1, 5]
    a20, a21, a22 = s3[2, 3], s3[2, 4], s3[2, 5]
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    inv_det = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
    al0 = (c00 * r0 + (a02 * a21 - a01 * a22) * r1 + (a01 * a12 - a02 * a11) * r2) * inv_det
    al1 = (c01 * r0 + (a00 * a22 - a02 * a20) * r1 + (a02 * a10 - a00 * a12) * r2) * inv_det
    al2 = (c02 * r0 + (a01 * a20 - a00 * a21) * r1 + (a00 * a11 - a01 * a10) * r2) * inv_det
    out[9], out[10], out[11] = al0, al1, al2
    out[6] = y0 - s3[3, 0] * al0 - s3[3, 1] * al1 - s3[3, 2] * al2
    out[7] = y1 - s3[4, 0] * al0 - s3[4, 1] * al1 - s3[4, 2] * al2
    out[8] = y2 - s3[5, 0] * al0 - s3[5, 1] * al1 - s3[5, 2] * al2


@njit(cache=True, inline="always", error_model="numpy")
def deriv(x: Arr, f_act: Arr, top: Arr, base: Arr, legp: Arr, body: Arr, com: Arr,
          inertia_o: Arr, springs: Arr, cmodal: Arr, mover: Arr, ainv: Arr, rot: Arr, jac: Arr,
          dl: Arr, q: Arr, s3: Arr, xdot: Arr) -> None:
    """xdot (12,) <- dx/dt at state x with actuator forces f_act (6,) N.

    xdot[6:12] is [a_O, alpha] (m/s^2, rad/s^2); rot, jac, dl are left filled at x.
    mover = M_a (6, 6), ainv = (m E + M_a,tt)^-1 (3, 3); s3 (6, 6) scratch.
    """
    cy, sy, cz, sz = rotation_of(x[3], x[4], x[5], rot)
    forces_at(x, f_act, top, base, legp, body, com, inertia_o, springs, cmodal, rot, jac, dl,
              q)
    solve_mass(rot, mover, ainv, body, com, inertia_o, q, s3, xdot)
    w0, w1, w2 = x[9], x[10], x[11]
    xdot[0], xdot[1], xdot[2] = x[6], x[7], x[8]
    rxd = (cz * w0 + sz * w1) / cy
    xdot[3] = rxd
    xdot[4] = -sz * w0 + cz * w1
    xdot[5] = w2 + sy * rxd


def kernel_args(p: PlantParams) -> tuple[Arr, Arr, Arr, Arr, Arr, Arr, Arr, Arr]:
    """The parameter arrays in the order `generalized_force` takes them after (x, f_act)."""
    return (p.top_m, p.base_m, p.legp, p.body, p.com_m, p.inertia_o, p.springs, p.c_modal)


def mover_mass(p: PlantParams) -> np.ndarray:
    """M_a (6, 6) = sum_i m_a,i J_i^T J_i at home, kg (and kg m, kg m^2)."""
    top, base = p.top_m, p.base_m
    u = (top - base) / np.linalg.norm(top - base, axis=1)[:, None]
    jac = np.hstack([u, np.cross(top, u)])
    result: np.ndarray = jac.T @ (p.legp[:, 3:4] * jac)
    return result


def translational_inverse(p: PlantParams) -> np.ndarray:
    """(m E + M_a,tt)^-1 (3, 3), the constant block solve_mass needs."""
    return np.linalg.inv(p.body[0] * np.eye(3) + mover_mass(p)[:3, :3])


def mass_at(p: PlantParams, x: np.ndarray) -> np.ndarray:
    """The full (symmetric) mass matrix M (6, 6) at state x."""
    from microvib.plant_sim.core import kinematics as kin

    mass = np.zeros((6, 6))
    mass_matrix(kin.rotation_matrix(x[3:6]), mover_mass(p), p.body, p.com_m, p.inertia_o,
                mass)
    return np.tril(mass) + np.tril(mass, -1).T


def energy_j(p: PlantParams, x: np.ndarray) -> float:
    """Total mechanical energy (J) at state x (12,): kinetic (body + movers) + potential
    (leg springs, leg preload, end stops, gravity, unloading springs); 0 at rest at home."""
    from microvib.plant_sim.core import kinematics as kin

    rot = kin.rotation_matrix(x[3:6])
    length = kin.leg_lengths(p.top_m, p.base_m, x[:6])
    twist = x[6:12]
    kin_e = 0.5 * twist @ mass_at(p, x) @ twist
    d = length - p.legp[:, 0]
    over = np.maximum(np.abs(d) - p.body[3], 0.0)
    pot = np.sum(0.5 * p.legp[:, 1] * d**2 - p.legp[:, 4] * d + 0.5 * p.body[2] * over**2)
    pot += p.body[0] * p.body[1] * (x[2] + (rot @ p.com_m)[2] - p.com_m[2])
    dz = x[2] + (p.springs[:, :3] @ rot.T)[:, 2] - p.springs[:, 5]
    pot += np.sum(-p.springs[:, 4] * dz + 0.5 * p.springs[:, 3] * dz**2)
    return float(kin_e + pot)
