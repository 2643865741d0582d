"""A small linear plant of the paper rig for the controller's tests (no plant_sim needed).

Rigid body about O (39 kg, COM 25.86 mm above O, inertia of paper-rig.md), six legs of
stiffness k along the paper geometry, three vertical unloading springs, 3 % modal
damping: the linear model of paper-rig.md (modes 1.647 ... 4.167 Hz). Leg forces are held
over each tick (zero-order hold) and the state advances by the exact ZOH discretisation;
the output is the true 6-DOF acceleration at O at each tick. `frf()` is the exact FRF of
this discrete system, `frf_continuous()` the textbook one.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.linalg import eigh, expm

from microvib.proto.messages import ChannelInfo, LegLimits, PlantInfo

A_MM = np.array([[74.456, -90.621, -40.0], [74.456, 90.621, -40.0], [41.252, 109.791, -40.0],
                 [-115.708, 19.170, -40.0], [-115.708, -19.170, -40.0],
                 [41.252, -109.791, -40.0]])
B_MM = np.array([[193.165, -49.621, -223.729], [193.165, 49.621, -223.729],
                 [-53.609, 192.096, -223.729], [-139.556, 142.475, -223.729],
                 [-139.556, -142.475, -223.729], [-53.609, -192.096, -223.729]])
FS = 5000


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def paper_jacobian() -> np.ndarray:
    a, b = A_MM * 1e-3, B_MM * 1e-3
    u = (a - b) / np.linalg.norm(a - b, axis=1)[:, None]
    return np.hstack([u, np.cross(a, u)])


@dataclass(frozen=True)
class LinearRig:
    """M, C, K (6, 6) about O, J (6, 6); leg_k_n_m the stiffness actually used."""

    m: np.ndarray
    c: np.ndarray
    k: np.ndarray
    j: np.ndarray


def paper_rig(stiffness_factor: float = 1.0, zeta: float = 0.03, mass_kg: float = 39.0
              ) -> LinearRig:
    j = paper_jacobian()
    s = _skew(np.array([0.0, 0.0, 25.86e-3]))
    i_o = np.diag([0.212454, 0.212454, 0.463296]) - mass_kg * s @ s
    m = np.block([[mass_kg * np.eye(3), -mass_kg * s], [mass_kg * s, i_o]])
    k = 4378.9 * stiffness_factor * j.T @ j
    for ang in np.radians([60.0, 180.0, 300.0]):
        p = np.array([0.14 * np.cos(ang), 0.14 * np.sin(ang), 0.0])
        r = np.hstack([[0, 0, 1.0], np.cross(p, [0, 0, 1.0])])
        k = k + 1264.5 * np.outer(r, r)
    w2, v = eigh(k, m)  # v^T M v = I
    mv = m @ v
    c = mv @ np.diag(2 * zeta * np.sqrt(w2)) @ mv.T
    return LinearRig(m, c, k, j)


def modes_hz(rig: LinearRig) -> np.ndarray:
    return np.sqrt(eigh(rig.k, rig.m, eigvals_only=True)) / (2 * np.pi)


@njit(cache=True)
def _step(ad, bd, cy, dy, x, force, out):
    for t in range(force.shape[0]):
        f = force[t]
        out[t] = cy @ x + dy @ f
        x[:] = ad @ x + bd @ f


class LinearPlant:
    """Discrete (ZOH) linear plant: step_block(force (B, 6) N) -> accel (B, 6) SI."""

    def __init__(self, rig: LinearRig, noise_m_s2: float = 0.0, seed: int = 1) -> None:
        minv = np.linalg.inv(rig.m)
        a = np.block([[np.zeros((6, 6)), np.eye(6)], [-minv @ rig.k, -minv @ rig.c]])
        b = np.vstack([np.zeros((6, 6)), minv @ rig.j.T])
        e = expm(np.block([[a, b], [np.zeros((6, 18))]]) / FS)
        self.ad, self.bd = e[:12, :12].copy(), e[:12, 12:].copy()
        self.cy = np.hstack([-minv @ rig.k, -minv @ rig.c])
        self.dy = minv @ rig.j.T
        self.x = np.zeros(12)
        self.rig = rig
        self.noise = noise_m_s2
        self.rng = np.random.default_rng(seed)

    def step_block(self, force: np.ndarray) -> np.ndarray:
        out = np.empty_like(force)
        _step(self.ad, self.bd, self.cy, self.dy, self.x, np.ascontiguousarray(force), out)
        if self.noise:
            out += self.rng.normal(0.0, self.noise, out.shape) * np.array([1, 1, 1, 10, 10,
                                                                          10.0])
        return out

    def frf(self, freqs_hz: np.ndarray) -> np.ndarray:
        """Exact FRF of the discrete system, (n, 6, 6) complex, DOF i per N on leg j."""
        out = []
        for f in np.atleast_1d(freqs_hz):
            z = np.exp(2j * np.pi * f / FS)
            out.append(self.cy @ np.linalg.solve(z * np.eye(12) - self.ad, self.bd) + self.dy)
        return np.array(out)


def frf_continuous(rig: LinearRig, freqs_hz: np.ndarray) -> np.ndarray:
    """-w^2 (K + jwC - w^2 M)^-1 J^T: (n, 6, 6) complex."""
    out = []
    for f in np.atleast_1d(freqs_hz):
        w = 2 * np.pi * f
        out.append(-w**2 * np.linalg.solve(rig.k + 1j * w * rig.c - w**2 * rig.m, rig.j.T))
    return np.array(out)


def plant_info(peak_force_n: float = 45.0, stroke_m: float = 2e-3, rig: str = "paper",
               band_hz: tuple[float, float] = (5.0, 300.0)) -> PlantInfo:
    ch = ChannelInfo(name="a1x", position_m=[0.1, 0, 0], direction=[1, 0, 0],
                     sensitivity_v_per_m_s2=0.102, range_v=10.0, bits=24)
    lim = LegLimits(peak_force_n=peak_force_n, continuous_force_n=16.0, stroke_m=stroke_m,
                    max_speed_m_s=0.05)
    return PlantInfo(rig=rig, kind="fake-linear", tick_rate_hz=FS,
                     channels=[ch], limits=lim, jacobian=paper_jacobian().astype("<f8")
                     .tobytes(), band_hz=list(band_hz), watchdog_s=0.1)


class Loop:
    """Plc.drive -> plant -> Plc.feedback with `window` blocks in flight, in-process."""

    def __init__(self, plc, plant, block_ticks: int, window: int = 4) -> None:
        self.plc, self.plant, self.b, self.w = plc, plant, block_ticks, window
        self.k = 0
        self.inflight: deque = deque()
        self.out = np.zeros((block_ticks, 6))
        self.valid = True
        self.drop_feedback = False
        self.max_force = 0.0

    def step(self, n_blocks: int = 1) -> None:
        for _ in range(n_blocks):
            self.plc.drive(self.k, self.out)
            self.max_force = max(self.max_force, float(np.abs(self.out).max()))
            accel = self.plant.step_block(self.out)
            self.inflight.append((self.k, accel))
            self.k += self.b
            if len(self.inflight) >= self.w:
                k0, a = self.inflight.popleft()
                if not self.drop_feedback:
                    self.plc.feedback(k0, a, self.valid)

    def run_until(self, pred, max_s: float) -> bool:
        """Step until pred() is true (checked every block); False on timeout."""
        for _ in range(int(max_s * FS / self.b)):
            if pred():
                return True
            self.step()
        return bool(pred())

    def seconds(self, s: float) -> None:
        self.step(round(s * FS / self.b))
