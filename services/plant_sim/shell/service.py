"""The plant service: the simulated rig as a device on the driver kit (microvib.driver).

The kit does the contract as for every plant (its `Driver` shell around the pure
`PlantCore`: decode -> core -> encode): tick accounting (stale blocks dropped and counted,
a new epoch resynchronises, short gaps are stepped on the held command), force limiting,
the drive watchdog and its ramp, free-running when the master is gone or realtime blocks
stop, `plant/info`, `plant/status`, `plant/events`, the token `alive/plant`. This module
only adapts the core `Plant` to the kit's `Device`: each step integrates the rig at the
kit's tick label (the noise is keyed on (seed, k)) and returns the volts, the force the
actuators produced, the end stops and the true noise-free accel6 at O in platform axes (a
verification dataset for recordings, `SensorBlock.accel6_true`).

The watchdog's hold is the rig's `actuator.watchdog_s`, its ramp `actuator.ramp_down_s`;
the commands the kit hands over are already held and ramped, so the Plant steps every
block as fresh (its own watchdog, for library users stepping it alone, stays clear).
"""

from __future__ import annotations

import logging
import threading
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field

from microvib.driver import Driver, DriverConfig, Step
from microvib.plant_sim.core.info import plant_info
from microvib.plant_sim.core.plant import Plant, PlantKind
from microvib.plant_sim.core.rig import Rig
from microvib.proto import messages as m
from microvib.proto import realtime as rt
from microvib.proto.settings import Frozen, LinkSettings
from microvib.proto.transport import Link

log = logging.getLogger("microvib.plant")


class PlantSettings(Frozen):
    """Settings of the plant process (TOML + MICROVIB_PLANT_<FIELD> environment)."""

    link: LinkSettings = Field(default_factory=LinkSettings)
    rig_file: str = ""  # "" -> the bundled paper rig
    model: Literal["nonlinear", "linear", "passthrough"] = "nonlinear"
    grace_s: Annotated[float, Field(gt=0, le=10)] = 0.05
    free_run_block_ticks: Annotated[int, Field(ge=1, le=5000)] = 50
    status_period_s: Annotated[float, Field(gt=0, le=60)] = 0.2
    # SCHED_FIFO, locked memory, 1 ns timer slack in realtime runs (proto/realtime.py)
    realtime: rt.RealtimeSettings = rt.RealtimeSettings()
    max_gap_ticks: Annotated[int, Field(ge=0, le=10_000_000)] = 50_000
    max_block_ticks: Annotated[int, Field(ge=1, le=50_000)] = 50_000


class SimDevice:
    """The core Plant as a kit device (module docstring); buffers allocated once."""

    def __init__(self, plant: Plant, info: m.PlantInfo, max_block_ticks: int) -> None:
        self.plant, self.info = plant, info
        self._volts = np.zeros((max_block_ticks, plant.n_channels))
        self._fapp = np.zeros((max_block_ticks, 6))
        # drive meters for plant/status: peaks since the last status (the kit's lock)
        self._meter_force = np.zeros(6)
        self._meter_current = np.zeros(6)
        self._meter_stroke = np.zeros(6)

    def describe(self) -> m.PlantInfo:
        return self.info

    def step_at(self, k0: int, force_n: np.ndarray) -> Step:
        """Ticks [k0, k0 + n) on the commands force_n (n, 6) N (held/ramped by the kit)."""
        n = force_n.shape[0]
        flags = self.plant.step_block(k0, force_n, self._volts[:n], self._fapp[:n], True)
        self._meter(n)
        return Step(self._volts[:n], self._fapp[:n], flags.endstop_legs,
                    self.plant.accel_platform[:n])

    def step(self, force_n: np.ndarray) -> Step:
        return self.step_at(self.plant.k_next, force_n)

    def _meter(self, n: int) -> None:
        """Fold the block into the drive meters (a few 6-vectors). Stroke from the
        linearised kinematics, leg extension = J pose."""
        np.maximum(self._meter_force, np.abs(self._fapp[:n]).max(axis=0),
                   out=self._meter_force)
        np.maximum(self._meter_current, np.abs(self.plant.currents_a),
                   out=self._meter_current)
        self._meter_stroke[:] = np.abs(self.plant.model.jac @ self.plant.state[:6])

    def meters(self) -> dict[str, Any]:
        """PlantStatus's drive meters (peaks since the last call), then reset."""
        p = self.plant.params
        out = {"leg_force_n": self._meter_force.tolist(),
               "leg_current_a": self._meter_current.tolist(),
               "leg_stroke_m": self._meter_stroke.tolist(),
               "current_limit_a": p.peak_force_n / p.kf_nominal_n_a}
        self._meter_force[:] = 0.0
        self._meter_current[:] = 0.0
        return out


def driver_config(settings: PlantSettings, rig: Rig) -> DriverConfig:
    """The kit's timing from the plant's settings and the rig's watchdog ramp."""
    return DriverConfig(pacing="any", grace_s=settings.grace_s,
                        free_block_ticks=settings.free_run_block_ticks,
                        ramp_s=rig.actuator.ramp_down_s,
                        status_period_s=settings.status_period_s,
                        max_gap_ticks=settings.max_gap_ticks,
                        max_block_ticks=settings.max_block_ticks)


class PlantService:
    """One running plant (see the module docstring). `run()` blocks until `stop()`."""

    def __init__(self, settings: PlantSettings, rig: Rig) -> None:
        self.settings, self.rig = settings, rig
        self.plant = Plant(rig, settings.model, max_block=settings.max_block_ticks)
        info = plant_info(rig, settings.model, settings.link.rig)
        self.device = SimDevice(self.plant, info, settings.max_block_ticks)
        self._stop = threading.Event()
        self.link = Link(settings.link, "plant", announce=False)
        self.driver = Driver(self.device, self.link, driver_config(settings, rig))

    def run(self) -> None:
        """Free-run and status loop (the kit's); returns after stop()."""
        self.driver.run(self._stop)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        core = self.driver.core
        log.info("plant down: %d drive blocks, %.1f us each on average, %d stale, "
                 "decode errors %s", core.blocks_in,
                 1e6 * self.driver.busy_s / max(core.blocks_in, 1), core.keeper.stale,
                 dict(self.link.decode_errors))
        self.driver.close()
        self.link.close()


def warm_up(rig: Rig, model: PlantKind) -> None:
    """Compile (or load from numba's cache) the model's kernels on a throwaway plant, before
    the process takes its real-time priority: a cold compile at SCHED_FIFO held a core for
    20-40 s beside the other services' start-up."""
    scratch = Plant(rig, model, max_block=2)
    scratch.step_block(0, np.zeros((2, 6)), np.zeros((2, scratch.n_channels)),
                       np.zeros((2, 6)))
