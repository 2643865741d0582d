"""The block stepper: watchdog ramp-down, saturation, end stops, pass-through, blocks."""

from __future__ import annotations

import numpy as np

from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import Rig

FS = 5000


def _step(plant: Plant, k0: int, cmd: np.ndarray | None, n: int, fresh: bool = True):
    volts, fapp = np.zeros((n, plant.n_channels)), np.zeros((n, 6))
    flags = plant.step_block(k0, cmd, volts, fapp, fresh)
    return flags, volts, fapp


def test_watchdog_holds_then_ramps_to_zero_and_reports(ideal: Rig) -> None:
    plant = Plant(ideal, "linear", max_block=FS)
    wd = round(ideal.actuator.watchdog_s * FS)
    cmd = np.full((500, 6), 3.0)
    flags, _, _ = _step(plant, 0, cmd, 500)
    assert not flags.watchdog_tripped
    # watchdog_s without fresh drive: the held command stays applied, no trip yet
    flags, _, fapp = _step(plant, 500, None, wd - 1, fresh=False)
    assert not flags.watchdog_tripped
    np.testing.assert_allclose(fapp[-1], 3.0, rtol=1e-3)
    # then it trips, and the force is gone within 100 ms of the last fresh tick (hold,
    # ramp and the amplifier's tail)
    flags, _, fapp = _step(plant, 499 + wd, None, 500, fresh=False)
    assert flags.watchdog_tripped
    ramp = fapp[:, 0]
    assert np.all(np.diff(ramp[5:round(ideal.actuator.ramp_down_s * FS)]) <= 1e-12)  # monotonic
    np.testing.assert_allclose(fapp[round(0.1 * FS) - wd + 1:], 0.0, atol=1e-9)
    # fresh drive clears it
    flags, _, _ = _step(plant, 999 + wd, np.zeros((10, 6)), 10)
    assert not flags.watchdog_tripped


def test_saturation_is_clamped_and_flagged(ideal: Rig) -> None:
    plant = Plant(ideal, "nonlinear", max_block=200)
    cmd = np.zeros((200, 6))
    cmd[:, 2] = 100.0
    cmd[:, 4] = -100.0
    cmd[:, 5] = np.nan  # garbage becomes 0 N, flagged
    flags, _, fapp = _step(plant, 0, cmd, 200)
    assert flags.saturated_legs == (1 << 2) | (1 << 4) | (1 << 5)
    peak = ideal.actuator.peak_force_n
    np.testing.assert_allclose(fapp[-1, [2, 4]], [peak, -peak], rtol=1e-6)
    assert np.all(np.isfinite(fapp)) and abs(fapp[-1, 5]) < 1e-12


def test_endstops_are_reported(ideal: Rig) -> None:
    for kind in ("nonlinear", "linear"):
        plant = Plant(ideal, kind, max_block=10)
        x = np.zeros(12)
        x[2] = 3e-3  # 3 mm up: every leg beyond its 2 mm stroke (legs at 55.7 deg)
        plant.set_state(x)
        flags, _, _ = _step(plant, 0, np.zeros((10, 6)), 10)
        assert flags.endstop_legs == 0b111111, kind
        plant = Plant(ideal, kind, max_block=10)
        flags, _, _ = _step(plant, 0, np.zeros((10, 6)), 10)
        assert flags.endstop_legs == 0


def test_passthrough_is_a_fixed_linear_map(ideal: Rig) -> None:
    plant = Plant(ideal, "passthrough", max_block=100)
    cmd = np.random.default_rng(1).standard_normal((100, 6))
    _, v1, _ = _step(plant, 0, cmd, 100)
    _, v2, _ = _step(plant, 100, 2 * cmd, 100)
    np.testing.assert_allclose(v2, 2 * v1, rtol=1e-12, atol=1e-15)
    gain = np.linalg.lstsq(cmd, v1, rcond=None)[0]
    np.testing.assert_allclose(cmd @ gain, v1, atol=1e-12)


def test_block_size_does_not_change_the_result(paper: Rig) -> None:
    n = 2000
    cmd = np.random.default_rng(2).standard_normal((n, 6))
    results = []
    for b in (1, 37, 250, 2000):
        plant = Plant(paper, "nonlinear", max_block=b)
        volts, fapp = np.zeros((n, 12)), np.zeros((n, 6))
        for k0 in range(0, n, b):
            m = min(b, n - k0)
            plant.step_block(k0, cmd[k0:k0 + m], volts[k0:k0 + m], fapp[k0:k0 + m])
        results.append((volts, plant.state))
    for volts, state in results[1:]:
        assert np.array_equal(volts, results[0][0])
        assert np.array_equal(state, results[0][1])


def test_larger_blocks_than_allocated_are_accepted(ideal: Rig) -> None:
    plant = Plant(ideal, "linear", max_block=4)
    _flags, volts, _ = _step(plant, 0, np.ones((40, 6)), 40)
    assert volts.shape == (40, 12) and plant.accel_true.shape[0] >= 40
