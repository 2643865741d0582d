"""The channel table as arrays, and calibration from volts to m/s^2.

The table comes from `PlantInfo.channels` (proto). Positions are relative to O in the
platform frame (m); directions are the sensing axes in the platform frame (normalised here);
sensitivities convert V to m/s^2; range_v and bits describe the ADC.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from microvib.proto import messages as m


class ChannelTableError(ValueError):
    """A channel table that cannot be used (names the channel and the field)."""


@dataclass(frozen=True, eq=False)
class ChannelTable:
    """Per-channel constants, all arrays of length C (or (C, 3)), SI units.

    position_m: (C, 3) m, relative to O. direction: (C, 3) unit vectors.
    sensitivity_v_per_m_s2: (C,) V per m/s^2. range_v: (C,) ADC full scale +/-, V.
    bits: (C,) ADC bits. noise_density_m_s2_rthz: (C,) (m/s^2)/sqrt(Hz), 0 if unknown.
    sensitivity_tol_rel, alignment_tol_rad: (C,) standard uncertainties of the calibration
    (relative; rad per tilt angle), 0 if unknown.
    """

    names: tuple[str, ...]
    position_m: np.ndarray
    direction: np.ndarray
    sensitivity_v_per_m_s2: np.ndarray
    range_v: np.ndarray
    bits: np.ndarray
    noise_density_m_s2_rthz: np.ndarray
    sensitivity_tol_rel: np.ndarray | None = None
    alignment_tol_rad: np.ndarray | None = None

    @property
    def n_channels(self) -> int:
        return len(self.names)

    @property
    def lsb_v(self) -> np.ndarray:
        """(C,) V: one ADC step, 2 range / 2^bits."""
        return 2.0 * self.range_v / np.exp2(self.bits.astype(np.float64))

    @classmethod
    def from_channels(cls, channels: Sequence[m.ChannelInfo]) -> ChannelTable:
        """Build and check the table from the plant's channel list."""
        if not channels:
            raise ChannelTableError("channels: the plant reported no channels")
        pos = np.array([c.position_m for c in channels], dtype=np.float64)
        dirs = np.array([c.direction for c in channels], dtype=np.float64)
        for i, c in enumerate(channels):
            if not np.all(np.isfinite(pos[i])):
                raise ChannelTableError(f"channels[{i}] ({c.name}).position_m: not finite")
            norm = float(np.linalg.norm(dirs[i]))
            if not np.isfinite(norm) or norm < 1e-9:
                raise ChannelTableError(f"channels[{i}] ({c.name}).direction: must be a "
                                        f"non-zero finite vector (got {c.direction})")
            dirs[i] /= norm
        return cls(
            names=tuple(c.name for c in channels),
            position_m=pos,
            direction=dirs,
            sensitivity_v_per_m_s2=np.array([c.sensitivity_v_per_m_s2 for c in channels]),
            range_v=np.array([c.range_v for c in channels], dtype=np.float64),
            bits=np.array([c.bits for c in channels], dtype=np.int64),
            noise_density_m_s2_rthz=np.array([c.noise_density_m_s2_rthz for c in channels],
                                             dtype=np.float64),
            sensitivity_tol_rel=np.array([c.sensitivity_tol_rel for c in channels], float),
            alignment_tol_rad=np.array([c.alignment_tol_rad for c in channels], float),
        )


def volts_to_m_s2(volts: np.ndarray, table: ChannelTable,
                  out: np.ndarray | None = None) -> np.ndarray:
    """Calibrate raw channels: (B, C) V -> (B, C) m/s^2 along each sensing axis."""
    result: np.ndarray = np.divide(volts, table.sensitivity_v_per_m_s2, out=out)
    return result
