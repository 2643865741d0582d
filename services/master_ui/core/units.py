"""Operator units at the edge: mg for translations, mrad/s^2 for rotations.

Everything inside microvib is SI (m/s^2, rad/s^2); only what an operator reads or types is
converted, here, per axis in the order of `AXES` (x, y, z, rx, ry, rz).
"""

from __future__ import annotations

import numpy as np

from microvib.proto.messages import AXES
from microvib.proto.testspec import AXIS_SCALE, AXIS_UNIT, MG_M_S2, MRAD

MRAD_S2 = MRAD  # 1 mrad/s^2 in rad/s^2
UNITS = AXIS_UNIT
SCALE_SI = AXIS_SCALE
"""SI value of one operator unit per axis, shape (6,)."""
__all__ = ["LABELS", "MG_M_S2", "MRAD_S2", "SCALE_SI", "UNITS", "accel6_to_operator",
           "axis_index", "from_operator", "to_operator", "unit_of"]
LABELS = ("ATx", "ATy", "ATz", "ARx", "ARy", "ARz")
"""The paper's curve names (Figures 9-11)."""


def axis_index(axis: str) -> int:
    """Index of `axis` in AXES; ValueError naming the allowed axes."""
    try:
        return AXES.index(axis)
    except ValueError:
        raise ValueError(f"unknown axis {axis!r}: one of {', '.join(AXES)}") from None


def unit_of(axis: str) -> str:
    """The operator unit of an axis: 'mg' or 'mrad/s^2'."""
    return UNITS[axis_index(axis)]


def to_operator(axis: str, value_si: float) -> float:
    """An SI acceleration (m/s^2 or rad/s^2) in the axis's operator unit."""
    result: float = float(value_si) / SCALE_SI[axis_index(axis)]
    return result


def from_operator(axis: str, value: float) -> float:
    """An operator-unit value (mg or mrad/s^2) in SI."""
    result: float = float(value) * SCALE_SI[axis_index(axis)]
    return result


def accel6_to_operator(accel_si: np.ndarray) -> np.ndarray:
    """accel (n, 6) SI -> (n, 6) in mg (columns 0-2) and mrad/s^2 (columns 3-5)."""
    result: np.ndarray = np.asarray(accel_si, dtype=float) / SCALE_SI
    return result
