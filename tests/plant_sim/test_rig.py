"""Rig model and file format: the paper rig loads, round-trips, and bad rigs name the field."""

from __future__ import annotations

import numpy as np
import pytest

from microvib.plant_sim.core.rig import Rig, RigError, rig_from_dict, rig_to_toml
from microvib.plant_sim.rig_file import load_rig
from tests.plant_sim.conftest import other_rig_dict, paper_dict


def test_paper_rig_matches_the_reference_geometry(paper: Rig) -> None:
    top, base = paper.joints()
    # paper-rig.md, legs 1 and 4 (mm)
    np.testing.assert_allclose(top[0] * 1e3, [74.456, -90.621, -40.0], atol=1e-3)
    np.testing.assert_allclose(base[3] * 1e3, [-139.556, 142.475, -223.729], atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(top - base, axis=1), 0.222552, atol=1e-6)
    assert len(paper.channels()) == 12
    np.testing.assert_allclose(paper.body.inertia_o_kg_m2()[0, 0], 0.2385, atol=1e-4)


def test_toml_round_trip(paper: Rig, other: Rig, tmp_path) -> None:
    for rig in (paper, other):
        path = tmp_path / f"{rig.name}.toml"
        path.write_text(rig_to_toml(rig))
        assert load_rig(path) == rig


def test_ideal_switches_off_noise_spread_and_misalignment(paper: Rig) -> None:
    ideal = paper.ideal()
    assert not ideal.sensors.noise and not ideal.sensors.quantise
    assert ideal.sensors.misalignment_rad == 0 and not ideal.spread.enabled
    assert paper.sensors.noise and paper.spread.enabled  # the original is untouched


def _refused(data: dict, field: str) -> str:
    with pytest.raises(RigError) as err:
        rig_from_dict(data, "bad.toml")
    msg = str(err.value)
    assert field in msg, msg
    return msg


def test_non_positive_mass_is_refused() -> None:
    d = paper_dict()
    d["body"]["mass_kg"] = 0.0
    assert "greater than 0" in _refused(d, "body.mass_kg")


def test_inertia_not_positive_definite_is_refused() -> None:
    d = paper_dict()
    d["body"]["inertia_com_kg_m2"] = [[0.2, 0, 0], [0, -0.1, 0], [0, 0, 0.4]]
    assert "positive definite" in _refused(d, "body")


def test_unknown_key_is_refused() -> None:
    d = paper_dict()
    d["legs"]["stifness_n_m"] = 1.0
    assert "Extra inputs" in _refused(d, "legs.stifness_n_m")


def test_millimetres_typed_as_metres_are_refused() -> None:
    d = paper_dict()
    d["geometry"]["generated"]["top_radius_m"] = 117.285
    _refused(d, "geometry.generated.top_radius_m")


def test_singular_jacobian_at_home_is_refused() -> None:
    d = other_rig_dict()
    top = np.array(d["geometry"]["top_joints_m"])
    base = top.copy()
    base[:, 2] -= 0.2  # six parallel vertical legs: no lateral stiffness, J singular
    d["geometry"]["base_joints_m"] = base.tolist()
    assert "singular" in _refused(d, "geometry")


def test_sensors_that_cannot_span_six_dof_are_refused() -> None:
    d = paper_dict()
    # four z-only accelerometers see z, rx, ry but never x, y, rz
    d["sensors"]["accelerometers"] = [
        {"name": f"Z{i}", "position_m": [0.1 * np.cos(a), 0.1 * np.sin(a), 0.0],
         "axes": [[0.0, 0.0, 1.0]]} for i, a in enumerate([0.0, 1.6, 3.1, 4.7])]
    assert "six DOF" in _refused(d, "sensors.accelerometers")


def test_geometry_needs_exactly_one_form() -> None:
    d = paper_dict()
    d["geometry"]["top_joints_m"] = other_rig_dict()["geometry"]["top_joints_m"]
    _refused(d, "geometry")


def test_explicit_joints_equal_generated(paper: Rig) -> None:
    d = paper_dict()
    top, base = paper.joints()
    d["geometry"] = {"top_joints_m": top.tolist(), "base_joints_m": base.tolist()}
    rig = rig_from_dict(d)
    np.testing.assert_allclose(rig.joints()[0], top)
    np.testing.assert_allclose(rig.joints()[1], base)
