"""Eq. (9) for line spectra against the model FRF, on the paper rig and on another rig."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from microvib.plant_sim.core.inverse_dynamics import (
    amplifier_command_n,
    line_forces_n,
    model_mck,
    rig_line_forces_n,
)
from microvib.plant_sim.core.linear import frf_model, linear_model
from microvib.plant_sim.core.rig import rig_from_dict
from microvib.plant_sim.rig_file import load_rig


def other_rig():
    """A rig unlike the paper's: lighter, COM off-axis, coupled inertia, stiffer legs,
    heavier movers, springs below the COM, a faster amplifier."""
    d = load_rig(None).model_dump(mode="json", exclude_none=True)
    d["name"] = "other"
    d["body"] = {"mass_kg": 22.0, "com_m": [0.012, -0.006, 0.045],
                 "inertia_com_kg_m2": [[0.15, 0.01, -0.004], [0.01, 0.18, 0.006],
                                       [-0.004, 0.006, 0.25]]}
    d["legs"].update(stiffness_n_m=7000.0, damping_n_s_m=12.0, mover_mass_kg=0.3)
    d["unloading"].update(stiffness_n_m=900.0, attach_z_m=0.0)
    d["actuator"]["amplifier_bandwidth_hz"] = 2500.0
    return rig_from_dict(d).ideal()


RIGS = {"paper": lambda: load_rig(None).ideal(), "other": other_rig}
FREQS = np.array([5.0, 12.5, 40.0, 60.0, 120.0, 300.0])


def _targets(n: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    amp = np.concatenate([np.full(3, 5e-3), np.full(3, 0.05)])
    return amp * (rng.standard_normal((n, 6)) + 1j * rng.standard_normal((n, 6)))


@pytest.mark.parametrize("name", list(RIGS))
def test_forces_reproduce_targets_through_the_model_frf(name: str) -> None:
    rig = RIGS[name]()
    accel = _targets(FREQS.size)
    forces = rig_line_forces_n(rig, FREQS, accel)
    cmd = amplifier_command_n(forces, FREQS, rig.actuator.amplifier_bandwidth_hz)
    h = frf_model(rig, FREQS, continuous=True)  # (f, dof, leg), per N commanded
    got = np.einsum("fij,fj->fi", h, cmd)
    scale = np.abs(accel).max(axis=1, keepdims=True)
    assert_allclose(got / scale, accel / scale, rtol=0, atol=1e-9)


def test_bare_forces_fall_short_by_the_amplifier_lag() -> None:
    rig = load_rig(None).ideal()
    accel = _targets(FREQS.size)
    forces = rig_line_forces_n(rig, FREQS, accel)
    h = frf_model(rig, FREQS, continuous=True)
    got = np.einsum("fij,fj->fi", h, forces)
    lag = 1.0 / (1.0 + 1j * FREQS / rig.actuator.amplifier_bandwidth_hz)
    assert_allclose(got, accel * lag[:, None], rtol=1e-8)


def test_sampled_amplifier_compensation_matches_the_discrete_frf() -> None:
    # the sampled form is what the 5 kHz plant shows; only ZOH effects on the (slow)
    # mechanics remain, far below 0.1 %
    rig = load_rig(None).ideal()
    accel = _targets(FREQS.size)
    forces = rig_line_forces_n(rig, FREQS, accel)
    cmd = amplifier_command_n(forces, FREQS, rig.actuator.amplifier_bandwidth_hz, 2e-4)
    got = np.einsum("fij,fj->fi", frf_model(rig, FREQS), cmd)
    scale = np.abs(accel).max(axis=1, keepdims=True)
    assert_allclose(np.abs(got) / scale, np.abs(accel) / scale, rtol=0, atol=5e-4)


def test_each_term_of_eq9() -> None:
    # pure mass, pure damping, pure stiffness: F = J^-T {M A, C A/(jw), -K A/w^2}
    rng = np.random.default_rng(3)
    jac = rng.standard_normal((6, 6)) + 3 * np.eye(6)
    mat = rng.standard_normal((6, 6))
    accel = _targets(2)
    freqs = np.array([10.0, 50.0])
    w = 2 * np.pi * freqs[:, None]
    zero = np.zeros((6, 6))
    jti = np.linalg.inv(jac.T)
    for args, expect in (
        ((mat, zero, zero), accel @ mat.T),
        ((zero, mat, zero), (accel / (1j * w)) @ mat.T),
        ((zero, zero, mat), (-accel / w**2) @ mat.T),
    ):
        got = line_forces_n(*args, jac, freqs, accel)
        assert_allclose(got, expect @ jti.T, rtol=1e-10, atol=1e-14)


def test_model_mass_matrix_is_symmetric_and_positive() -> None:
    m, c, _, _ = model_mck(linear_model(other_rig()))
    assert_allclose(m, m.T, atol=1e-12)
    assert np.linalg.eigvalsh(m).min() > 0
    assert_allclose(c, c.T, atol=1e-9)


def test_bad_inputs_are_refused() -> None:
    eye = np.eye(6)
    with pytest.raises(ValueError, match="freqs_hz"):
        line_forces_n(eye, eye, eye, eye, np.array([0.0]), np.zeros((1, 6)))
    with pytest.raises(ValueError, match="shape"):
        line_forces_n(eye, eye, eye, eye, np.array([10.0]), np.zeros((2, 6)))
    with pytest.raises(ValueError, match="bandwidth_hz"):
        amplifier_command_n(np.zeros((1, 6)), np.array([10.0]), -1.0)
    assert_allclose(amplifier_command_n(np.ones((1, 6)), np.array([10.0]), None), 1.0)
