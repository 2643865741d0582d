"""A complete plant driver on the kit: a 6-DOF suspended table (mass, spring, damper in
pose coordinates about O) on a hexapod, with four triaxial accelerometers, one rotated.

A driver for real hardware has the same two methods: `describe()` returns the rig's
calibration sheet and limits, `step()` writes the leg forces to the amplifiers and reads the
ADC. Run it against a lab started with `microvib lab --plant external` (which prints the
endpoint, rig key and credentials to use):

    MICROVIB_CONNECT=tcp/127.0.0.1:7447 MICROVIB_RIG=paper MICROVIB_USER=plant \
    MICROVIB_PASSWORD=... python examples/example_driver.py [--realtime]
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.linalg import expm

from microvib.driver import DriverConfig, Step, serve
from microvib.proto import messages as m

DT_S, SENS_V_PER_M_S2 = m.TICK_S, 0.1019716           # 1 V/g accelerometers
MASS = np.diag([30.0, 30.0, 30.0, 0.6, 0.6, 0.9])      # kg, kg m^2 (pose coordinates at O)
MODES_HZ, ZETA = np.array([3.0, 3.0, 4.0, 3.5, 3.5, 4.5]), 0.1
STIFF = MASS @ np.diag((2 * np.pi * MODES_HZ) ** 2)    # N/m, N m/rad
DAMP = 2 * ZETA * MASS @ np.diag(2 * np.pi * MODES_HZ)  # N s/m, N m s/rad
STROKE_M = 0.005                                        # +/- leg stroke to the end stops


def hexapod() -> np.ndarray:
    """The Jacobian at home (6, 6): row i = [u_i, a_i x u_i], leg i from base to top."""
    top_a, base_a = np.radians([-50, 50, 70, 170, 190, 290]), np.radians([-15, 15, 105, 135,
                                                                          225, 255])
    top = np.stack([0.12 * np.cos(top_a), 0.12 * np.sin(top_a), np.full(6, -0.04)], 1)
    base = np.stack([0.2 * np.cos(base_a), 0.2 * np.sin(base_a), np.full(6, -0.22)], 1)
    u = (top - base) / np.linalg.norm(top - base, axis=1)[:, None]
    return np.hstack([u, np.cross(top, u)])


def sensors() -> tuple[np.ndarray, np.ndarray]:
    """Positions (12, 3) m and sensing directions (12, 3): S4 is mounted turned 90 deg."""
    pos = np.repeat([[0.1, 0.1, 0], [-0.1, 0.1, 0], [-0.1, -0.1, 0], [0.1, -0.1, 0]], 3, 0)
    dirs = np.tile(np.eye(3), (4, 1))
    dirs[9:12] = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]
    return pos, dirs


class SuspendedTable:
    """State x = [q, qd] (12,); exact zero-order-hold discretisation at 5 kHz."""

    def __init__(self) -> None:
        self.jac = hexapod()
        self.pos, self.dirs = sensors()
        minv = np.linalg.inv(MASS)
        a = np.block([[np.zeros((6, 6)), np.eye(6)], [-minv @ STIFF, -minv @ DAMP]])
        b = np.vstack([np.zeros((6, 6)), minv @ self.jac.T])   # per leg force
        big = expm(np.block([[a, b], [np.zeros((6, 18))]]) * DT_S)
        self.ad, self.bd = big[:12, :12], big[:12, 12:]
        self.acc_x, self.acc_f = a[6:], b[6:]                     # qdd = acc_x x + acc_f f
        self.chan = np.hstack([self.dirs, np.cross(self.pos, self.dirs)]) * SENS_V_PER_M_S2
        self.x, self.f_prev = np.zeros(12), np.zeros(6)

    def describe(self) -> m.PlantInfo:
        chans = [m.ChannelInfo(name=f"S{c // 3 + 1}{'xyz'[c % 3]}", position_m=p.tolist(),
                               direction=d.tolist(), sensitivity_v_per_m_s2=SENS_V_PER_M_S2,
                               range_v=10.0, bits=24, sensitivity_tol_rel=0.002)
                 for c, (p, d) in enumerate(zip(self.pos, self.dirs, strict=True))]
        return m.PlantInfo(
            rig="", kind="example-table", tick_rate_hz=m.TICK_RATE_HZ,
            channels=chans, limits=m.LegLimits(peak_force_n=100.0, continuous_force_n=40.0,
                                               stroke_m=STROKE_M, max_speed_m_s=0.1),
            jacobian=m.pack_matrix(self.jac), band_hz=[2.0, 400.0], watchdog_s=0.05,
            rig_toml="# examples/example_driver.py: suspended table, modes 3-4.5 Hz\n",
            model_m=m.pack_matrix(MASS), model_c=m.pack_matrix(DAMP),
            model_k=m.pack_matrix(STIFF))

    def step(self, force_n: np.ndarray) -> Step:
        accel, stops = np.empty((force_n.shape[0], 6)), np.zeros(6, bool)
        for t, f in enumerate(force_n):
            stops |= np.abs(self.jac @ self.x[:6]) > STROKE_M  # the legs' limit switches
            # the sample at the start of tick t, before f acts: the force of tick t - 1
            accel[t] = self.acc_x @ self.x + self.acc_f @ self.f_prev
            self.x = self.ad @ self.x + self.bd @ f
            self.f_prev = f
        return Step(accel @ self.chan.T, force_applied_n=force_n, accel6_true=accel,
                    endstop_legs=int(np.sum(stops << np.arange(6))))


if __name__ == "__main__":
    pacing = "realtime" if "--realtime" in sys.argv else "any"
    raise SystemExit(serve(SuspendedTable(), DriverConfig(pacing=pacing)))
