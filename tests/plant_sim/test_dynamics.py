"""The nonlinear model: equilibrium at home, consistency with kinematics, energy."""

from __future__ import annotations

import numpy as np

from microvib.plant_sim.core import dynamics as dyn
from microvib.plant_sim.core import kinematics as kin
from microvib.plant_sim.core.linear import linear_model
from microvib.plant_sim.core.params import plant_params
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import Rig


def _q(rig: Rig, x: np.ndarray, f: np.ndarray | None = None) -> tuple[np.ndarray, dyn.Work]:
    p = plant_params(rig)
    w = dyn.Work()
    q = np.zeros(6)
    dyn.generalized_force(x, np.zeros(6) if f is None else f, *dyn.kernel_args(p), w.rot,
                          w.jac, w.dl, q)
    return q, w


def _one_spring(rig: Rig) -> Rig:
    """One unloading spring off the COM: it cannot balance the moment, the legs must."""
    unl = rig.unloading.model_copy(update={"points_m": ((0.05, 0.02, 0.0),)})
    return rig.model_copy(update={"unloading": unl})


def test_home_is_an_equilibrium(paper: Rig, other: Rig) -> None:
    for rig in (paper, other, _one_spring(other)):
        q, _ = _q(rig, np.zeros(12))
        np.testing.assert_allclose(q, 0.0, atol=1e-9)


def test_springs_carry_the_weight_and_legs_the_rest(paper: Rig, other: Rig) -> None:
    p = plant_params(paper)
    np.testing.assert_allclose(p.springs[:, 4], 39.0 * 9.80665 / 3, rtol=1e-12)
    np.testing.assert_allclose(p.legp[:, 4], 0.0, atol=1e-9)
    np.testing.assert_allclose(plant_params(other).springs[:, 4].sum(), 24.0 * 9.80665)
    assert np.abs(plant_params(_one_spring(other)).legp[:, 4]).max() > 0.5


def test_leg_forces_enter_through_the_kinematic_jacobian(other: Rig) -> None:
    x = np.zeros(12)
    x[:6] = [1e-3, -5e-4, 2e-4, 0.004, -0.003, 0.006]
    top, base = other.joints()
    jac = kin.jacobian(top, base, x[:6])
    f = np.array([1.0, -2.0, 0.5, 3.0, -1.0, 2.0])
    q1, w = _q(other, x, f)
    q0, _ = _q(other, x)
    np.testing.assert_allclose(w.jac, jac, atol=1e-12)
    np.testing.assert_allclose(q1 - q0, jac.T @ f, atol=1e-12)


def test_stiffness_is_kjtj_plus_springs_plus_tilt_terms(ideal: Rig, other: Rig) -> None:
    """K from the nonlinear forces = k J^T J + k_s g g^T + tilt (preload z_s - gravity z_c)."""
    for rig in (ideal, other.ideal(), _one_spring(other.ideal())):
        p = plant_params(rig)
        lm = linear_model(rig)
        k_exp = lm.jac.T @ (p.legp[:, 1:2] * lm.jac)
        weight = p.body[0] * p.body[1]
        tilt = np.sum(p.springs[:, 4] * p.springs[:, 2]) - weight * p.com_m[2]
        for s in p.springs:
            g = np.hstack([[0, 0, 1.0], np.cross(s[:3], [0, 0, 1.0])])
            k_exp += s[3] * np.outer(g, g)
        k_exp[3, 3] += tilt
        k_exp[4, 4] += tilt
        # leg preload f0 adds its own geometric stiffness; none on the ideal paper rig
        if np.abs(p.legp[:, 4]).max() == 0:
            np.testing.assert_allclose(lm.k, k_exp, rtol=1e-6, atol=1e-6 * np.abs(k_exp).max())
        else:
            assert np.abs(lm.k - k_exp).max() < 0.05 * np.abs(k_exp).max()


def test_mass_matrix_is_symmetric_positive_definite(other: Rig) -> None:
    p = plant_params(other)
    m = dyn.mass_at(p, np.r_[1e-3, 0, 0, 0.05, -0.03, 0.1, np.zeros(6)])
    np.testing.assert_allclose(m, m.T)
    assert np.linalg.eigvalsh(m).min() > 0


def test_energy_of_undamped_unforced_model_is_conserved(other: Rig) -> None:
    """10 s emulated, no damping, no force, a kick in every DOF: relative drift < 1e-6."""
    rig = other.ideal()
    rig = rig.model_copy(update={"legs": rig.legs.model_copy(update={"damping_n_s_m": 0.0})})
    plant = Plant(rig, "nonlinear", max_block=5000)
    x0 = np.zeros(12)
    x0[6:] = [2e-3, -3e-3, 1.5e-3, 0.02, -0.015, 0.03]
    plant.set_state(x0)
    e0 = plant.energy_j()
    volts, fapp, zero = np.zeros((5000, 14)), np.zeros((5000, 6)), np.zeros((5000, 6))
    worst = 0.0
    for n in range(10):
        plant.step_block(n * 5000, zero, volts, fapp)
        worst = max(worst, abs(plant.energy_j() - e0) / e0)
    assert worst < 1e-6, worst
    assert np.abs(plant.state[:6]).max() > 1e-5  # it really moved
