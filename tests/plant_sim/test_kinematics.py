"""Kinematics: the Jacobian against finite differences, forward kinematics by Newton."""

from __future__ import annotations

import numpy as np
import pytest

from microvib.plant_sim.core import kinematics as kin
from microvib.plant_sim.core.rig import Rig

POSES = [np.zeros(6), np.array([1e-3, -2e-3, 5e-4, 0.01, -0.02, 0.03]),
         np.array([-4e-3, 3e-3, -2e-3, -0.05, 0.04, -0.08])]


@pytest.mark.parametrize("pose", POSES)
def test_jacobian_is_the_derivative_of_leg_lengths(paper: Rig, other: Rig,
                                                   pose: np.ndarray) -> None:
    """l_dot = J [v; omega]: move along a small twist and compare the leg length change."""
    for rig in (paper, other):
        top, base = rig.joints()
        jac = kin.jacobian(top, base, pose)
        rot = kin.rotation_matrix(pose[3:])
        h = 1e-6
        for j in range(6):
            twist = np.zeros(6)
            twist[j] = 1.0
            lengths = []
            for s in (+h, -h):
                # advance the pose by s * twist: translation, then rotation about base axes
                dr = s * twist[3:]
                theta = np.linalg.norm(dr)
                k = dr / theta if theta > 0 else np.zeros(3)
                kx = kin.skew(k)
                drot = np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx
                r_new = drot @ rot
                p_new = pose[:3] + s * twist[:3]
                ra = top @ r_new.T
                lengths.append(np.linalg.norm(p_new + ra - base, axis=1))
            fd = (lengths[0] - lengths[1]) / (2 * h)
            np.testing.assert_allclose(jac[:, j], fd, rtol=1e-6, atol=1e-9)


def test_pose_jacobian_against_finite_differences(other: Rig) -> None:
    top, base = other.joints()
    pose = POSES[2]
    h = 1e-7
    fd = np.array([(kin.leg_lengths(top, base, pose + h * e)
                    - kin.leg_lengths(top, base, pose - h * e)) / (2 * h) for e in np.eye(6)]).T
    np.testing.assert_allclose(kin.pose_jacobian(top, base, pose), fd, rtol=1e-6, atol=1e-9)


def test_jacobian_rows_at_home_are_u_and_a_cross_u(paper: Rig) -> None:
    top, base = paper.joints()
    u = (top - base) / np.linalg.norm(top - base, axis=1)[:, None]
    np.testing.assert_allclose(kin.jacobian(top, base), np.hstack([u, np.cross(top, u)]))


@pytest.mark.parametrize("pose", POSES[1:])
def test_forward_kinematics_inverts_inverse_kinematics(other: Rig, pose: np.ndarray) -> None:
    top, base = other.joints()
    lengths = kin.leg_lengths(top, base, pose)
    np.testing.assert_allclose(kin.forward_kinematics(top, base, lengths), pose, atol=1e-12)


def test_forward_kinematics_reports_unreachable(paper: Rig) -> None:
    top, base = paper.joints()
    with pytest.raises(ValueError, match="did not converge"):
        # legs 1 and 2: |l2 - l1| exceeds |a1 - a2| + |b1 - b2| (0.28 m), no pose exists
        kin.forward_kinematics(top, base, np.array([0.1, 0.6] * 3), max_iter=30)
