"""The block stepper: one emulated rig, advanced a block of ticks at a time.

Public interface (used by the plant service and by the co-simulation):

    plant = Plant(rig, kind="nonlinear")          # or "linear", "passthrough"
    flags = plant.step_block(k0, force_cmd_n, volts_out, force_applied_out, fresh=True)

- force_cmd_n (B, 6) N: the leg force commands for ticks [k0, k0 + B); ignored (may be
  None) when fresh is False: the actuators then hold the last fresh command and the drive
  watchdog counts those ticks (trip after rig.actuator.watchdog_s, then a linear ramp to 0 N
  over ramp_down_s). volts_out (B, C) V and force_applied_out (B, 6) N are written in place.
- Returns BlockFlags(saturated_legs, endstop_legs, watchdog_tripped) (bit j = leg j + 1).
- plant.accel_platform[:B] (B, 6): the same in platform axes (what the sensors see, the
  truth a recording's /verification holds); the linear kinds' frames coincide.
- plant.accel_true[:B] (B, 6): the true [a_O, alpha] at O of the last block (base axes,
  m/s^2, rad/s^2), sampled like the volts; plant.state: the true state (copy), see
  `state_names`; plant.k_next: the tick after the last block stepped.

Kinds: "nonlinear" (RK4 of dynamics.py), "linear" (exact ZOH of linear.py, sensors
linearised), "passthrough" (no dynamics: acc = M^-1 J^T F, for pipeline benchmarks).
Sampling: outputs of tick k are taken at t_k, before the tick's command acts (kernels.py).
The same (rig, kind, inputs) always give the same outputs, whatever the block sizes.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np

from microvib.plant_sim.core import actuator, kernels
from microvib.plant_sim.core import dynamics as dyn
from microvib.plant_sim.core.linear import linear_model_from_params
from microvib.plant_sim.core.params import plant_params
from microvib.plant_sim.core.rig import Rig
from microvib.plant_sim.core.sensors import linear_readout, quadratic_readout

PlantKind = Literal["nonlinear", "linear", "passthrough"]
KINDS: tuple[str, ...] = ("nonlinear", "linear", "passthrough")


class BlockFlags(NamedTuple):
    """What happened during one block: leg bitmasks and the watchdog."""

    saturated_legs: int
    endstop_legs: int
    watchdog_tripped: bool


class Plant:
    """An emulated rig (see the module docstring). Not thread-safe: one caller steps it."""

    def __init__(self, rig: Rig, kind: PlantKind = "nonlinear", max_block: int = 1000) -> None:
        if kind not in KINDS:
            raise ValueError(f"kind {kind!r}: expected one of {', '.join(KINDS)}")
        self.rig = rig
        self.kind = kind
        self.params = p = plant_params(rig)
        self.model = linear_model_from_params(p)
        self.n_channels = p.n_channels
        dt = p.dt_s
        a = rig.actuator
        self._watchdog_ticks = (round(a.watchdog_s / dt), max(1, round(a.ramp_down_s / dt)))
        self._mechanics = kernels.Mechanics(*dyn.kernel_args(p), dyn.mover_mass(p),
                                            dyn.translational_inverse(p))
        self._amplifiers = kernels.Amplifiers(
            p.kf_n_a, np.array([p.kf_nominal_n_a]), *kernels.stage_gains(p.amp_w_rad_s, dt),
            np.exp(-p.amp_w_rad_s * dt))
        g = p.body[1] if p.measure_gravity else 0.0
        scal = np.array([p.noise_sigma_m_s2, p.adc_lsb_v, p.adc_range_v, g])
        smat, gmat = linear_readout(p.pos_m, p.dir_true, g)
        self._readout = kernels.Readout(smat, p.dir_true, quadratic_readout(p.pos_m, p.dir_true),
                                        p.sens_true_v_per_m_s2, scal, p.seed)
        lm = self.model
        self._linear = kernels.LinearArrays(lm.ad, lm.bd, lm.c_acc, p.kf_n_a, lm.jac,
                                            float(p.body[3]), gmat)
        self._pass_gain = np.linalg.solve(lm.m, lm.jac.T * p.kf_n_a / p.kf_nominal_n_a)
        dyn_work = dyn.Work()
        self._work = kernels.work(dyn_work.rot, dyn_work.jac, dyn_work.dl, dyn_work.q,
                                  dyn_work.mass)
        self._z_next = np.zeros(18)
        self._alloc(max_block)
        self.reset()

    def _alloc(self, n: int) -> None:
        self._dem = np.zeros((n, 6))
        self.accel_true = np.zeros((n, 6))
        self.accel_platform = np.zeros((n, 6))

    def reset(self, k_next: int = 0) -> None:
        """Back to rest at home, watchdog clear, next tick `k_next`."""
        self.x = np.zeros(12)        # nonlinear state (kinematics.py / dynamics.py)
        self.cur = np.zeros(6)       # coil currents, A
        self.z = np.zeros(18)        # linear state (linear.py)
        self.wd = actuator.new_state()
        self.k_next = k_next

    @property
    def state(self) -> np.ndarray:
        """The true mechanical state (12,) [pose (6), twist (6)], m, rad, m/s, rad/s."""
        if self.kind == "linear":
            return self.z[:12].copy()
        return self.x.copy()

    def set_state(self, x: np.ndarray) -> None:
        """Set the mechanical state (12,) (currents keep their values)."""
        self.x[:] = x
        self.z[:12] = x

    @property
    def currents_a(self) -> np.ndarray:
        """Coil currents (6,) A."""
        return (self.z[12:18] if self.kind == "linear" else self.cur).copy()

    def step_block(self, k0: int, force_cmd_n: np.ndarray | None, volts_out: np.ndarray,
                   force_applied_out: np.ndarray, fresh: bool = True) -> BlockFlags:
        """Advance the block [k0, k0 + B); B = len(volts_out). See the module docstring."""
        n = volts_out.shape[0]
        if n > self._dem.shape[0]:
            self._alloc(n)  # grows once; the steady state allocates nothing
        cmd = force_cmd_n if fresh and force_cmd_n is not None else self._dem
        sat, tripped = actuator.condition_block(cmd, n, fresh, self.wd,
                                                self.params.peak_force_n,
                                                *self._watchdog_ticks, self._dem)
        endstop = self._physics(k0, n, volts_out, force_applied_out)
        self.k_next = k0 + n
        return BlockFlags(int(sat), int(endstop), bool(tripped))

    def _physics(self, k0: int, n: int, volts: np.ndarray, fapp: np.ndarray) -> int:
        out = kernels.Outputs(self.accel_true, self.accel_platform, fapp, volts)
        if self.kind == "nonlinear":
            return kernels.nonlinear_block(self.x, self.cur, self._dem, n, k0, self._mechanics,
                                           self._amplifiers, self._readout, self._work, out)
        if self.kind == "linear":
            mask = kernels.linear_block(self.z, self._dem, n, k0, self._linear, self._readout,
                                        self._z_next, out)
        else:
            mask = kernels.passthrough_block(self._dem, n, k0, self._pass_gain, self._readout,
                                             out)
        self.accel_platform[:n] = self.accel_true[:n]  # linearised: the frames coincide
        return mask

    def energy_j(self) -> float:
        """Mechanical energy of the nonlinear state (J), 0 at rest at home."""
        return dyn.energy_j(self.params, self.x)


state_names = ("x", "y", "z", "rx", "ry", "rz", "vx", "vy", "vz", "wx", "wy", "wz")
