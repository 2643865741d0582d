"""Test data for the DAQ: channel tables, exact rigid-body motion, synthetic sensor blocks.

Sensor model (exact rigid body, platform frame): a_c = d_c . (a_O + alpha x r_c
+ w x (w x r_c)), with w the angular velocity that integrates alpha (zero mean).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from microvib.daq.core.channels import ChannelTable
from microvib.proto import messages as m
from microvib.proto.arrays import pack
from microvib.proto.estimation import fit_lines

G_M_S2 = 9.80665
MG = G_M_S2 * 1e-3
FS = m.TICK_RATE_HZ


def triax_channels(radius_m: float = 0.12, angles_deg: Sequence[float] = (45, 135, 225, 315),
                   z_m: float = 0.0, sensitivity: float = 1.0 / G_M_S2, range_v: float = 10.0,
                   bits: int = 24, noise: float = 0.0) -> list[m.ChannelInfo]:
    """Triaxial accelerometers on a circle (1 V/g class): 3 channels per sensor."""
    out = []
    for s, ang in enumerate(angles_deg):
        a = np.deg2rad(ang)
        pos = [float(radius_m * np.cos(a)), float(radius_m * np.sin(a)), float(z_m)]
        for axis, d in zip("xyz", np.eye(3), strict=True):
            out.append(m.ChannelInfo(name=f"s{s + 1}{axis}", position_m=pos,
                                     direction=[float(x) for x in d],
                                     sensitivity_v_per_m_s2=sensitivity, range_v=range_v,
                                     bits=bits, noise_density_m_s2_rthz=noise))
    return out


def plant_info(channels: list[m.ChannelInfo], rig: str = "test") -> m.PlantInfo:
    limits = m.LegLimits(peak_force_n=45.0, continuous_force_n=16.0, stroke_m=2e-3,
                         max_speed_m_s=0.015)
    return m.PlantInfo(rig=rig, kind="test", tick_rate_hz=FS,
                       channels=channels, limits=limits, jacobian=m.pack_matrix(np.eye(6)),
                       band_hz=[5.0, 300.0], watchdog_s=0.1, seed=7,
                       rig_toml='name = "test"\n', software_version="test")


def rigid_motion(k0: int, n: int, lines: Sequence[tuple[float, Sequence[float], Sequence[float]]]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Acceleration at O (n, 6) and angular velocity (n, 3) for a sum of sinusoids.

    lines: (freq_hz, amplitude (6,) SI peak, phase (6,) rad) with accel = A cos(2 pi f t + p).
    """
    t = (k0 + np.arange(n)) / FS
    acc = np.zeros((n, 6))
    w = np.zeros((n, 3))
    for f, amp, ph in lines:
        arg = 2 * np.pi * f * t[:, None] + np.asarray(ph)[None, :]
        acc += np.asarray(amp)[None, :] * np.cos(arg)
        w += (np.asarray(amp)[3:] / (2 * np.pi * f))[None, :] * np.sin(arg[:, 3:])
    return acc, w


def sensor_accel(table: ChannelTable, acc: np.ndarray, w: np.ndarray | None = None
                 ) -> np.ndarray:
    """(n, C) m/s^2 along each channel's axis; centripetal term included when w is given."""
    r = table.position_m  # (C, 3)
    a_pt = acc[:, None, :3] + np.cross(acc[:, None, 3:], r[None, :, :])
    if w is not None:
        a_pt += np.cross(w[:, None, :], np.cross(w[:, None, :], r[None, :, :]))
    return np.einsum("ncj,cj->nc", a_pt, table.direction)


def sensor_volts(table: ChannelTable, acc: np.ndarray, w: np.ndarray | None = None
                 ) -> np.ndarray:
    return sensor_accel(table, acc, w) * table.sensitivity_v_per_m_s2[None, :]


def sensor_block(seq: int, k0: int, volts: np.ndarray) -> m.SensorBlock:
    n, c = volts.shape
    return m.SensorBlock(seq=seq, k0=k0, n_ticks=n, n_channels=c,
                         volts=pack(volts))


def demodulate(x: np.ndarray, k_start: int, freq_hz: float, fs: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude (C,) and phase (C,) rad of x (N, C) at one line (the shared joint fit)."""
    fit = fit_lines(x, k_start, np.array([freq_hz]), fs)
    return np.abs(fit.phasors[0]), np.angle(fit.phasors[0])
