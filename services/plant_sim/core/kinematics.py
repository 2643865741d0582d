"""Hexapod kinematics (numpy): rotation, inverse kinematics, Jacobian, forward kinematics.

Pose q = [x, y, z, rx, ry, rz] (m, rad): position of O in the base frame and XYZ Euler angles
(the paper's gamma, beta, alpha), R = Rz(rz) @ Ry(ry) @ Rx(rx) maps platform to base frame.
Twist = [v_O, omega] (m/s, rad/s), both in base-frame axes; omega = E(angles) @ angle_rates.
Leg i runs from base joint b_i to top joint a_i; u_i is its unit vector; leg rate
l_dot = J @ twist with row i of J = [u_i, (R a_i) x u_i] (a_i relative to O).
"""

from __future__ import annotations

import numpy as np

N_LEGS = 6


def rotation_matrix(angles_rad: np.ndarray) -> np.ndarray:
    """R = Rz(rz) Ry(ry) Rx(rx) for angles (3,) [rx, ry, rz] in rad; (3, 3)."""
    cx, cy, cz = np.cos(angles_rad)
    sx, sy, sz = np.sin(angles_rad)
    return np.array([
        [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
        [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
        [-sy, cy * sx, cy * cx],
    ])


def euler_rate_matrix(angles_rad: np.ndarray) -> np.ndarray:
    """E (3, 3) with omega (base frame) = E @ [rx_dot, ry_dot, rz_dot]; singular at ry = 90 deg."""
    _, ry, rz = angles_rad
    cy, sy, cz, sz = np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    return np.array([[cz * cy, -sz, 0.0], [sz * cy, cz, 0.0], [-sy, 0.0, 1.0]])


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix of v (3,): skew(v) @ w == cross(v, w)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def legs(top_m: np.ndarray, base_m: np.ndarray, pose: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse kinematics at `pose` (6,).

    Returns (lengths (6,) m, unit vectors u (6, 3), top joints relative to O in base axes
    r_a = R a_i (6, 3) m). top_m, base_m: (6, 3) joint coordinates at home relative to O.
    """
    rot = rotation_matrix(np.asarray(pose[3:6], float))
    r_a = top_m @ rot.T
    vec = np.asarray(pose[:3], float) + r_a - base_m
    length = np.linalg.norm(vec, axis=1)
    return length, vec / length[:, None], r_a


def leg_lengths(top_m: np.ndarray, base_m: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Leg lengths (6,) m at `pose`."""
    return legs(top_m, base_m, pose)[0]


def jacobian(top_m: np.ndarray, base_m: np.ndarray, pose: np.ndarray | None = None
             ) -> np.ndarray:
    """The 6x6 Jacobian at `pose` (home if None): leg rates (m/s) per twist [v_O, omega]."""
    pose = np.zeros(6) if pose is None else pose
    _, u, r_a = legs(top_m, base_m, pose)
    return np.hstack([u, np.cross(r_a, u)])


def pose_jacobian(top_m: np.ndarray, base_m: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """d(leg lengths)/d(pose) (6, 6) = J(pose) @ blockdiag(I, E(angles))."""
    t = np.eye(6)
    t[3:, 3:] = euler_rate_matrix(np.asarray(pose[3:6], float))
    return jacobian(top_m, base_m, pose) @ t


def forward_kinematics(top_m: np.ndarray, base_m: np.ndarray, lengths_m: np.ndarray,
                       guess: np.ndarray | None = None, tol_m: float = 1e-12,
                       max_iter: int = 50) -> np.ndarray:
    """The pose (6,) whose leg lengths are `lengths_m` (6,), by Newton iteration from `guess`
    (home if None). Raises ValueError when it does not converge (singular or unreachable)."""
    pose = np.zeros(6) if guess is None else np.array(guess, float)
    for _ in range(max_iter):
        err = leg_lengths(top_m, base_m, pose) - lengths_m
        if np.max(np.abs(err)) < tol_m:
            return pose
        pose = pose - np.linalg.solve(pose_jacobian(top_m, base_m, pose), err)
    raise ValueError(f"forward kinematics did not converge in {max_iter} iterations "
                     f"(residual {np.max(np.abs(err)):.3g} m)")
