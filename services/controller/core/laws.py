"""Control laws: how the leg-force phasors are corrected from a line estimate.

Any law implements `ControlLaw.update`; the PLC calls it between estimates (iterations of
eq. (15), or continuously in online mode). Shapes: force, measured, target (L, 6) complex
(N; SI accelerations at O); uncertainty (L, 6) SI, the standard uncertainty of each
measured amplitude; h_inv (L, 6, 6) complex, the (regularised) inverse FRF.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


class ControlLaw(Protocol):
    def update(self, force: np.ndarray, measured: np.ndarray, target: np.ndarray,
               uncertainty: np.ndarray, h_inv: np.ndarray) -> np.ndarray:
        """The next force phasors (L, 6) complex."""
        ...


def significant_error(measured: np.ndarray, target: np.ndarray, uncertainty: np.ndarray,
                      k: float) -> np.ndarray:
    """The error A_meas - A with its noise taken out: shrunk towards 0 by k standard
    uncertainties (soft threshold), so an error inside the noise gives no correction and
    a larger one is corrected only by the part the measurement can vouch for. (L, 6)."""
    err = measured - target
    mag = np.abs(err)
    with np.errstate(divide="ignore", invalid="ignore"):
        shrink = np.where(mag > 0, np.maximum(0.0, 1.0 - k * uncertainty / mag), 0.0)
    result: np.ndarray = err * np.nan_to_num(shrink)
    return result


def conditioned_gain(gain: float, h_inv: np.ndarray, cond_soft: float) -> np.ndarray:
    """(L,) gain per line: `gain` where the FRF is well conditioned, reduced as
    gain * cond_soft / cond(H) above cond_soft (an ill-conditioned inverse amplifies the
    FRF's own errors; a smaller step keeps the iteration contracting)."""
    cond = np.linalg.cond(h_inv)
    result: np.ndarray = gain * np.minimum(1.0, cond_soft / np.maximum(cond, 1.0))
    return result


@dataclass(frozen=True)
class Eq15:
    """Eq. (15) with errata 11: F_{j+1} = F_j - K H^-1 (A_j - A), 0 < gain <= 1 (1 =
    Newton), on the significant part of the error only (noise_k standard uncertainties
    taken out) and with the gain reduced on ill-conditioned lines (cond_soft)."""

    gain: float = 1.0
    noise_k: float = 2.0
    cond_soft: float = 100.0

    def update(self, force: np.ndarray, measured: np.ndarray, target: np.ndarray,
               uncertainty: np.ndarray, h_inv: np.ndarray) -> np.ndarray:
        err = significant_error(measured, target, uncertainty, self.noise_k)
        k = conditioned_gain(self.gain, h_inv, self.cond_soft)
        result: np.ndarray = force - k[:, None] * np.einsum("lij,lj->li", h_inv, err)
        return result


def secant_update(h: np.ndarray, h_inv: np.ndarray, step: np.ndarray, response: np.ndarray,
                  noise: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Broyden's rank-one refinement of the FRF per line from one measured step:
    H <- H + (dA - H dF) dF^H / (dF^H dF), so that H dF = dA exactly along the step and
    is unchanged across it. h, h_inv (L, 6, 6); step dF, response dA (L, 6) complex;
    noise (L,): a line is refined only where |dA| exceeds it (a step lost in the noise
    says nothing about the rig). Returns the new (H, H^-1); a line whose update would be
    singular keeps its old pair."""
    h, h_inv = h.copy(), h_inv.copy()
    for line in range(h.shape[0]):
        ds, da = step[line], response[line]
        norm2 = float(np.vdot(ds, ds).real)
        if norm2 <= 0.0 or np.linalg.norm(da) <= noise[line]:
            continue
        new = h[line] + np.outer(da - h[line] @ ds, ds.conj()) / norm2
        if np.linalg.cond(new) < 1e8:
            h[line], h_inv[line] = new, np.linalg.inv(new)
    return h, h_inv
