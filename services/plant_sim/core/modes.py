"""Modal analysis of the linearised rig: the generalised eigenproblem K phi = w^2 M phi.

Public interface:
- `modes(rig) -> list[Mode]` (six modes, ascending frequency) and `modes_of(m, k)`.
- `Mode`: n (1-based), freq_hz, dominant ("x", "y", "z", "rx", "ry", "rz"), description
  (Table 1 style, e.g. "Translation in the X-axis direction"), shape (6,) M-normalised,
  participation (6,) share of the modal kinetic energy per DOF.

Dominant DOF: the DOF with the largest share of the mode's kinetic energy, judged on
phi_i * sqrt(M_ii) (so metres and radians compare through the inertia they move).
Degenerate pairs (x/y, rx/ry in symmetric rigs) come out of an eigensolver as arbitrary
mixtures; within a cluster of equal frequencies the basis is rotated so each vector is
dominated by one DOF, ordered like the DOFs (x before y, rx before ry), as in Table 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from microvib.plant_sim.core.rig import Rig
from microvib.proto.messages import AXES

_DESCRIPTION = {
    "x": "Translation in the X-axis direction", "y": "Translation in the Y-axis direction",
    "z": "Translation in the Z-axis direction", "rx": "Rotation in the X-axis direction",
    "ry": "Rotation in the Y-axis direction", "rz": "Rotation in the Z-axis direction",
}
_CLUSTER_REL = 1e-6  # frequencies this close (relative) form one degenerate cluster


@dataclass(frozen=True, eq=False)
class Mode:
    """One natural mode; see the module docstring."""

    n: int
    freq_hz: float
    dominant: str
    description: str
    shape: np.ndarray
    participation: np.ndarray

    def as_dict(self) -> dict[str, object]:
        """The JSON form of `microvib modes --json` (one entry of "modes")."""
        return {"n": self.n, "freq_hz": self.freq_hz, "dominant": self.dominant,
                "description": self.description,
                "participation": [round(float(v), 6) for v in self.participation]}


def _clusters(w2: np.ndarray) -> list[list[int]]:
    groups: list[list[int]] = [[0]]
    for n in range(1, len(w2)):
        ref = w2[groups[-1][0]]
        if abs(w2[n] - ref) <= _CLUSTER_REL * max(abs(ref), 1e-30):
            groups[-1].append(n)
        else:
            groups.append([n])
    return groups


def _align(vecs: np.ndarray, scale: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Rotate a degenerate cluster's basis (6, r) so each vector is dominated by one DOF."""
    r = vecs.shape[1]
    weight = np.sum((vecs * scale[:, None]) ** 2, axis=1)
    dofs = np.sort(np.argsort(weight)[::-1][:r])
    new = vecs @ np.linalg.inv(vecs[dofs, :] * scale[dofs, None])
    for j in range(r):  # M-orthonormalise in DOF order (Gram-Schmidt in the M metric)
        v = new[:, j]
        for i in range(j):
            v = v - (new[:, i] @ m @ v) * new[:, i]
        new[:, j] = v / np.sqrt(v @ m @ v)
    return new


def modes_of(m: np.ndarray, k: np.ndarray) -> list[Mode]:
    """Modes of M (6, 6) and K (6, 6), ascending. Raises ValueError if K is not positive
    definite (an unstable or unsupported rig has no six natural frequencies)."""
    w2, vecs = scipy.linalg.eigh(k, m)
    if w2.min() <= 0:
        raise ValueError(f"stiffness matrix is not positive definite (lowest eigenvalue "
                         f"{w2.min():.4g}): the rig is unstable at home")
    scale = np.sqrt(np.diag(m))
    for group in _clusters(w2):
        if len(group) > 1:
            vecs[:, group] = _align(vecs[:, group], scale, m)
    out = []
    for n in range(6):
        phi = vecs[:, n]
        e = (phi * scale) ** 2
        share = e / e.sum()
        dom = AXES[int(np.argmax(share))]
        out.append(Mode(n=n + 1, freq_hz=float(np.sqrt(w2[n]) / (2 * np.pi)), dominant=dom,
                        description=_DESCRIPTION[dom], shape=phi.copy(), participation=share))
    return out


def modes(rig: Rig) -> list[Mode]:
    """The six natural modes of `rig`'s linearisation at home (per-leg spread included)."""
    from microvib.plant_sim.core.linear import linear_model

    lm = linear_model(rig)
    return modes_of(lm.m, lm.k)
