"""The simulated plant on the kit publishes the true accel6 at O in every SensorBlock (fresh,
gap-filled and free-running blocks alike), equal to what its core Plant computed; run
through the kit's pure PlantCore (no zenoh)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from microvib.driver.core import PlantCore
from microvib.plant_sim.core.info import plant_info
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import Rig
from microvib.plant_sim.shell.service import PlantSettings, SimDevice, driver_config
from microvib.proto import messages as m

B = 50


@pytest.fixture()
def core(paper: Rig) -> PlantCore:
    settings = PlantSettings(free_run_block_ticks=B, max_block_ticks=1000)
    info = plant_info(paper, "nonlinear", "t")
    return PlantCore(SimDevice(Plant(paper, "nonlinear", max_block=1000), info, 1000), info,
                     driver_config(settings, paper))


def _forces(n_blocks: int) -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    return [rng.normal(scale=2.0, size=(B, 6)) for _ in range(n_blocks)]


def test_every_sensor_block_carries_the_plants_true_accel6(core: PlantCore,
                                                           paper: Rig) -> None:
    forces = _forces(4)
    out: list[object] = []
    for i, f in enumerate(forces):
        if i == 2:
            continue  # a lost drive block: the plant steps its ticks on the held command
        out += core.on_drive(m.DriveBlock.of(seq=i, epoch=7, k0=i * B, force_n=f)).out
    out += core.free_run(2 * B)  # the master is gone: free-running blocks
    blocks = [b for b in out if isinstance(b, m.SensorBlock)]
    assert [(b.k0, b.free_running) for b in blocks] == [
        (0, False), (B, False), (2 * B, True), (3 * B, False), (4 * B, True), (5 * B, True)]
    # the same plant stepped alone (its own watchdog holding) gives the same truth, bit for bit
    ref = Plant(paper, "nonlinear")
    volts, fapp = np.zeros((B, ref.n_channels)), np.zeros((B, 6))
    for b in blocks:
        cmd = forces[b.k0 // B] if not b.free_running else None
        ref.step_block(b.k0, cmd, volts, fapp, fresh=not b.free_running)
        truth = b.accel6_true_array()
        assert_array_equal(truth, ref.accel_platform[:B])  # in platform axes, as accel6
        assert_array_equal(b.volts_array(), volts)
        assert_array_equal(b.force_applied_n_array(), fapp)
    assert np.abs(truth).max() > 0  # the plate is still moving, not an empty default


def test_the_truth_is_in_platform_axes() -> None:
    """Tilted by a static rotation about z, the platform's axes turn: a base-x acceleration
    reads along both platform x and y, as the sensors that ride on it see it."""
    from microvib.plant_sim.rig_file import load_rig

    plant = Plant(load_rig(None).ideal(), "nonlinear")
    x = plant.state
    x[5] = 0.01  # rz, rad
    plant.set_state(x)
    volts, fapp = np.zeros((B, plant.n_channels)), np.zeros((B, 6))
    plant.step_block(0, np.full((B, 6), 2.0), volts, fapp)
    base, body = plant.accel_true[:B], plant.accel_platform[:B]
    c, s = np.cos(0.01), np.sin(0.01)
    rt = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])  # R^T of a rotation about z
    np.testing.assert_allclose(body[:, :3], base[:, :3] @ rt.T, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(body[:, 3:], base[:, 3:] @ rt.T, rtol=1e-9, atol=1e-12)
