"""Rigs for the plant tests: the bundled paper rig and a second, deliberately different one."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from microvib.plant_sim.core.rig import Rig, rig_from_dict
from microvib.plant_sim.rig_file import PAPER_RIG, load_rig


def paper_dict() -> dict:
    """The bundled paper rig as a plain dict (a fresh copy each call)."""
    return tomllib.loads(PAPER_RIG.read_text())


def other_rig_dict() -> dict:
    """A valid rig unlike the paper's: explicit, irregular joints; lighter body with an
    off-axis COM and a full inertia tensor; four unloading springs at z = 0 (so gravity and
    preload tilt terms do not cancel, and the legs carry the residual as a preload); stiffer,
    less damped legs; a heavier mover; five accelerometers, one of them biaxial and skewed."""
    d = paper_dict()
    top, base = load_rig().joints()
    rng = np.random.default_rng(7)
    top = top + rng.normal(0, 0.006, top.shape)
    base = base + rng.normal(0, 0.008, base.shape)
    d["name"] = "other"
    d["seed"] = 99
    d["geometry"] = {"top_joints_m": top.tolist(), "base_joints_m": base.tolist()}
    d["body"] = {"mass_kg": 24.0, "com_m": [0.004, -0.003, 0.035],
                 "inertia_com_kg_m2": [[0.15, 0.004, -0.002], [0.004, 0.17, 0.003],
                                       [-0.002, 0.003, 0.26]]}
    d["legs"] = {"stiffness_n_m": 6500.0, "damping_n_s_m": 12.0, "mover_mass_kg": 0.2,
                 "endstop_stiffness_n_m": 1e5}
    d["unloading"] = {"stiffness_n_m": 900.0,
                      "points_m": [[0.13, 0.0, 0.0], [0.0, 0.12, 0.0], [-0.14, 0.01, 0.0],
                                   [0.0, -0.13, 0.0]]}
    d["actuator"]["amplifier_bandwidth_hz"] = 1500.0
    d["sensors"]["accelerometers"] = [
        {"name": "B1", "position_m": [0.10, 0.02, 0.0]},
        {"name": "B2", "position_m": [-0.05, 0.09, 0.0]},
        {"name": "B3", "position_m": [-0.06, -0.08, 0.0]},
        {"name": "B4", "position_m": [0.03, -0.11, 0.01]},
        {"name": "B5", "position_m": [0.0, 0.0, 0.02],
         "axes": [[0.6, 0.8, 0.0], [0.0, 0.0, 1.0]]},
    ]
    return d


@pytest.fixture(scope="session")
def paper() -> Rig:
    return load_rig(None)


@pytest.fixture(scope="session")
def ideal(paper: Rig) -> Rig:
    return paper.ideal()


@pytest.fixture(scope="session")
def other() -> Rig:
    return rig_from_dict(other_rig_dict(), "other")
