"""The bundled light-payload rig: loads by name and by file, validates, solves its static
preload, rests at home, and has its six suspension modes inside the test band (5.3-12 Hz,
as its file's header lists them) with 2 % damping in each."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from microvib.plant_sim.core.linear import linear_model
from microvib.plant_sim.core.modes import modes
from microvib.plant_sim.core.params import plant_params
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import Rig, validate_rig
from microvib.plant_sim.rig_file import BUNDLED_DIR, load_rig
from tests.plant_sim.test_modal_damping import damping_ratios

FILE = BUNDLED_DIR / "light-payload.toml"
# (freq_hz, dominant) of the nominal rig, as in the file's header
LISTED = [(5.49, "x"), (5.49, "y"), (7.62, "rz"), (10.19, "rx"), (10.19, "ry"), (11.69, "z")]


@pytest.fixture(scope="module")
def light() -> Rig:
    return load_rig(FILE)


def test_loads_by_file_and_by_name_and_validates(light: Rig) -> None:
    assert load_rig("light-payload") == light and load_rig(str(FILE)) == light
    assert light.name == "light-payload" and light.body.mass_kg == 12.0
    assert validate_rig(light) == []
    assert light.modal_damping is not None and light.modal_damping.ratio == 0.02
    paper = load_rig(None)
    assert light.sensors == paper.sensors and light.spread == paper.spread


def test_static_preload_carries_the_weight_and_home_is_at_rest(light: Rig) -> None:
    p = plant_params(light)
    weight_n = light.body.mass_kg * light.gravity_m_s2
    assert p.springs[:, 4].sum() == pytest.approx(weight_n, rel=1e-12)
    assert np.abs(p.legp[:, 4]).max() < 1e-9  # springs at the COM: no leg preload needed
    plant = Plant(light.ideal(), "nonlinear")
    n = 2500
    plant.step_block(0, np.zeros((n, 6)), np.zeros((n, plant.n_channels)), np.zeros((n, 6)))
    assert np.abs(plant.state).max() < 1e-12 and np.abs(plant.accel_true[:n]).max() < 1e-9


@pytest.mark.parametrize("as_built", [False, True], ids=["nominal", "as-built"])
def test_the_six_modes_sit_inside_the_band(light: Rig, as_built: bool) -> None:
    rig = light if as_built else light.model_copy(
        update={"spread": light.spread.model_copy(update={"enabled": False})})
    found = modes(rig)
    freqs = np.array([x.freq_hz for x in found])
    f_min, f_max = light.band_hz
    assert np.all((freqs > f_min) & (freqs < f_max))
    assert np.all((freqs > 5.3) & (freqs < 12.0)), freqs
    assert [x.dominant for x in found] == [d for _, d in LISTED]
    tol = 0.02 if as_built else 0.005  # the per-leg spread moves them by about 1 %
    assert_allclose(freqs, [f for f, _ in LISTED], rtol=tol)
    assert_allclose(damping_ratios(linear_model(rig)), 0.02, atol=1e-6)
