"""Control laws: how the leg-force phasors are corrected from a line estimate.

Any law implements `ControlLaw.update`; the PLC calls it between estimates (iterations of
eq. (15), or continuously in online mode). Shapes: force, measured, target (L, 6) complex
(N; SI accelerations at O); h_inv (L, 6, 6) complex, the (regularised) inverse FRF.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class ControlLaw(Protocol):
    def update(self, force: np.ndarray, measured: np.ndarray, target: np.ndarray,
               h_inv: np.ndarray) -> np.ndarray:
        """The next force phasors (L, 6) complex."""
        ...


@dataclass(frozen=True)
class Eq15:
    """Eq. (15) with errata 11: F_{j+1} = F_j - K H^-1 (A_j - A); 0 < gain <= 1 (1 = Newton)."""

    gain: float = 1.0

    def update(self, force: np.ndarray, measured: np.ndarray, target: np.ndarray,
               h_inv: np.ndarray) -> np.ndarray:
        err = measured - target
        return force - self.gain * np.einsum("lij,lj->li", h_inv, err)


@dataclass(frozen=True)
class OpenLoop:
    """No correction: the paper's tests (F0 only)."""

    def update(self, force: np.ndarray, measured: np.ndarray, target: np.ndarray,
               h_inv: np.ndarray) -> np.ndarray:
        return force
