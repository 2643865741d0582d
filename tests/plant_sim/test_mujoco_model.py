"""The MuJoCo hexapod against our linear model and modal analysis, on two rigs."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from numpy.testing import assert_allclose

from microvib.plant_sim.core.inverse_dynamics import model_mck
from microvib.plant_sim.core.linear import linear_model
from microvib.plant_sim.core.modes import modes
from microvib.plant_sim.core.mujoco_model import (
    MujocoHexapod,
    build_mjcf,
    spec_from_rig,
    split_inertia,
    static_preloads_n,
)
from microvib.plant_sim.core.rig import rig_from_dict
from microvib.plant_sim.rig_file import load_rig
from tests.plant_sim.test_inverse_dynamics import other_rig

RIGS = {"paper": lambda: load_rig(None).ideal(), "other": other_rig}


@pytest.fixture(scope="module", params=list(RIGS))
def pair(request):
    rig = RIGS[request.param]()
    return rig, MujocoHexapod(spec_from_rig(rig, amplifier=False))


def test_natural_frequencies_match_modal_analysis(pair) -> None:
    rig, hexapod = pair
    ours = np.array([m.freq_hz for m in modes(rig)])
    assert_allclose(hexapod.natural_frequencies_hz(), ours, rtol=2e-3)


def test_linearisation_matches_the_linear_model(pair) -> None:
    rig, hexapod = pair
    m, c, k, _ = model_mck(linear_model(rig))
    k_mj, c_mj, m_mj = hexapod.linearize()
    assert_allclose(m_mj, m, rtol=0, atol=1e-7 * np.abs(m).max())
    assert_allclose(c_mj, c, rtol=0, atol=1e-6 * np.abs(c).max())
    # the springs' 1 km anchors leave P/L = 0.1 N/m of lateral stiffness
    assert_allclose(k_mj, k, rtol=0, atol=2e-4 * np.abs(k).max())


def test_free_response_oscillates_at_the_first_mode() -> None:
    rig = load_rig(None).ideal()
    hexapod = MujocoHexapod(spec_from_rig(rig, amplifier=False))
    hexapod.data.qvel[2] = 1e-6  # a small kick in z: mode 4 alone by symmetry
    accel = np.zeros((5000, 6))
    hexapod.step_block(np.zeros((5000, 6)), accel)
    z = accel[:, 2]
    crossings = np.flatnonzero((z[:-1] < 0) & (z[1:] >= 0))
    period_s = np.mean(np.diff(crossings)) * 2e-4
    f_z = next(m.freq_hz for m in modes(rig) if m.dominant == "z")
    assert_allclose(1.0 / period_s, f_z, rtol=0.01)


def test_static_force_gives_rigid_body_acceleration(pair) -> None:
    rig, hexapod = pair
    hexapod.reset()
    lm = linear_model(rig)
    m, _, _, jac = model_mck(lm)
    force = np.array([[0.1, -0.2, 0.05, 0.3, -0.1, 0.2]])
    accel = np.zeros((1, 6))
    hexapod.step_block(force, accel)
    assert_allclose(accel[0], np.linalg.solve(m, jac.T @ force[0]), rtol=1e-9, atol=1e-12)


def test_home_is_the_static_equilibrium() -> None:
    # two springs cannot balance an off-axis COM: the legs carry the rest, home still holds
    d = other_rig().model_dump(mode="json", exclude_none=True)
    d["unloading"] = {"stiffness_n_m": 1500.0, "points_m": [[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0]]}
    rig = rig_from_dict(d)
    spec = spec_from_rig(rig)
    assert np.abs(spec.leg_preload_n).max() > 1.0
    hexapod = MujocoHexapod(spec)
    assert hexapod.equilibrium_residual_n < 1e-9
    assert np.abs(hexapod.data.qpos).max() < 1e-12
    idle = np.zeros((500, 6))
    hexapod.step_block(np.zeros((500, 6)), idle)
    assert np.abs(idle).max() < 1e-9


def test_preloads_balance_gravity() -> None:
    pts = np.array([[0.1, 0.02, 0.0], [-0.05, 0.1, 0.0], [-0.05, -0.1, 0.0]])
    top, base = load_rig(None).joints()
    springs, legs = static_preloads_n(pts, top, base, 30.0, np.array([0.01, 0.0, 0.02]), 9.8)
    assert_allclose(springs.sum(), 30.0 * 9.8)
    assert_allclose(springs @ pts[:, 0], 30.0 * 9.8 * 0.01, atol=1e-12)
    assert_allclose(springs @ pts[:, 1], 0.0, atol=1e-12)
    assert_allclose(legs, 0.0, atol=1e-9)


def test_non_rigid_body_inertia_is_split_onto_the_hinge() -> None:
    paper = np.diag([0.212454, 0.212454, 0.463296])
    body, armature = split_inertia(paper)
    assert_allclose(body + np.diag(armature), paper, atol=1e-15)
    p = np.linalg.eigvalsh(body)
    assert p[0] + p[1] >= p[2] and armature[2] == pytest.approx(0.038388, rel=1e-6)
    physical = np.diag([0.2, 0.3, 0.4])
    assert_allclose(split_inertia(physical)[1], 0.0)
    with pytest.raises(ValueError, match="inertia"):
        split_inertia(np.diag([1.0, 1.0, -1.0]))


def test_mjcf_compiles_with_amplifier_filters() -> None:
    spec = spec_from_rig(load_rig(None))
    model = mujoco.MjModel.from_xml_string(build_mjcf(spec))
    assert (model.ntendon, model.nu, model.na, model.nv) == (9, 9, 6, 6)
    assert_allclose(model.actuator_dynprm[:6, 0], 1.0 / (2 * np.pi * 1000.0))
    assert_allclose(model.tendon_armature[:6], 0.05)
    assert MujocoHexapod(spec).substeps == 2
