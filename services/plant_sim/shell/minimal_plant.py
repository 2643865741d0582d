"""A second, minimal plant: a free rigid body a = M^-1 J^T F on the driver kit.

It exists to show that nothing else changes when the plant does: it shares only
`microvib.proto` and `microvib.driver` with the rest (no plant_sim core), and passes the same
conformance suite (tests/conformance/). Linear, no stiffness, no amplifier, no noise; a
hexapod of 6 legs, 30 kg, 4 triaxial accelerometers. The sample of tick k is taken at its
start, before tick k's command acts: it sees the force of tick k - 1.
Run: python -m microvib.plant_sim.shell.minimal_plant (env MICROVIB_CONNECT, MICROVIB_RIG,
MICROVIB_USER, MICROVIB_PASSWORD as for every plant).
"""

from __future__ import annotations

import numpy as np

from microvib.driver import Step, serve
from microvib.proto import messages as m

PEAK_N, WATCHDOG_S = 40.0, 0.05
SENS = 0.1019716  # V per m/s^2 (1 V/g)


def geometry() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Jacobian (6, 6), sensor positions (12, 3), directions (12, 3)) at home."""
    ang = np.radians([-50, 50, 70, 170, 190, 290])
    top = np.stack([0.12 * np.cos(ang), 0.12 * np.sin(ang), np.full(6, -0.04)], 1)
    bang = np.radians([-15, 15, 105, 135, 225, 255])
    base = np.stack([0.2 * np.cos(bang), 0.2 * np.sin(bang), np.full(6, -0.22)], 1)
    u = (top - base) / np.linalg.norm(top - base, axis=1)[:, None]
    pos = np.repeat([[0.09, 0.09, 0], [-0.09, 0.09, 0], [-0.09, -0.09, 0], [0.09, -0.09, 0]], 3, 0)
    return np.hstack([u, np.cross(top, u)]), pos, np.tile(np.eye(3), (4, 1))


class FreeBody:
    """The device: volts of every channel, one tick behind the commanded force."""

    def __init__(self) -> None:
        self.jac, self.pos, self.dirs = geometry()
        self.mass = np.diag([30.0, 30.0, 30.0, 0.25, 0.25, 0.4])
        gain = np.linalg.solve(self.mass, self.jac.T)                   # accel6 per leg force
        rows = np.hstack([self.dirs, np.cross(self.pos, self.dirs)])    # channel per accel6
        self.volts_per_n = (rows @ gain).T * SENS                      # (6, 12)
        self.prev = np.zeros((1, 6))

    def describe(self) -> m.PlantInfo:
        chans = [m.ChannelInfo(name=f"S{c // 3 + 1}{'xyz'[c % 3]}",
                               position_m=self.pos[c].tolist(), direction=self.dirs[c].tolist(),
                               sensitivity_v_per_m_s2=SENS, range_v=10.0, bits=24)
                 for c in range(12)]
        return m.PlantInfo(
            rig="", kind="minimal", tick_rate_hz=m.TICK_RATE_HZ,
            channels=chans, limits=m.LegLimits(peak_force_n=PEAK_N, continuous_force_n=15.0,
                                               stroke_m=0.002, max_speed_m_s=0.05),
            jacobian=m.pack_matrix(self.jac), band_hz=[5.0, 300.0], watchdog_s=WATCHDOG_S)

    def step(self, force_n: np.ndarray) -> Step:
        seen = np.vstack([self.prev, force_n[:-1]])  # sample k sees the force of tick k - 1
        self.prev = force_n[-1:].copy()
        return Step(seen @ self.volts_per_n, force_applied_n=force_n)


def main() -> int:
    return serve(FreeBody(), env_prefix="MICROVIB_MINIMAL_")


if __name__ == "__main__":
    raise SystemExit(main())
