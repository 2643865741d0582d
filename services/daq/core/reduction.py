"""Least-squares reduction of C accelerometer channels to the 6-DOF acceleration at O.

Model of channel c at position r_c (from O, platform frame) with sensing axis d_c:

    a_c = d_c . (a_O + alpha x r_c + w x (w x r_c))
        = [d_c, r_c x d_c] . [a_O, alpha]  +  d_c . (w x (w x r_c))

The first term is linear in q'' = [ax, ay, az, alpha_x, alpha_y, alpha_z]; the rows
G_c = [d_c, r_c x d_c] form the geometry matrix G (C, 6) and the reduction is the (weighted)
pseudo-inverse P = (G^T W G)^-1 G^T W, accel6 = P a (W = 1/noise variance per channel when
every channel's noise density is known, else identity).

The centripetal term w x (w x r) is NEGLECTED: it is second order. For a sinusoidal rotation
of amplitude alpha at f, w = alpha / (2 pi f) and |w x (w x r)| / |alpha x r| = theta, the
rotation amplitude alpha / (2 pi f)^2 in rad. At the paper's largest rotation levels
(Table 4: rx 1000 mrad/s^2 at 6 Hz -> theta = 7.0e-4; rz 7316 mrad/s^2 at 20 Hz -> 4.6e-4)
that is below 0.07 % of the tangential term, i.e. about 1.1e-4 m/s^2 (0.011 mg) at 0.15 m,
and it lies at DC and 2f, not at the line frequency, so line estimates at f do not see it.
With a symmetric sensor layout (sum of positions zero) much of it also falls outside the
column space of G and is rejected by the least squares. Estimating w would need integrating
alpha (drift-prone) for a correction far below the 0.1 % accuracy asked for.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numba import njit

from microvib.daq.core.channels import ChannelTable
from microvib.proto import estimation as est
from microvib.proto.messages import AXES

RANK_RTOL = 1e-9  # singular values below this fraction of the largest count as zero


class SpanError(ValueError):
    """The channel set cannot resolve all six DOF (or only with a useless condition number)."""


geometry_matrix = est.geometry_matrix  # G (C, 6): row c = [d_c, r_c x d_c], shared


def calibration_budget(red: Reduction, table: ChannelTable) -> est.CalibrationBudget | None:
    """The calibration part of the line uncertainty for this reduction (proto.estimation
    calibration_budget), or None when the table states no tolerances."""
    s_tol, a_tol = table.sensitivity_tol_rel, table.alignment_tol_rad
    if not red.spans or s_tol is None or a_tol is None or not (
            np.any(s_tol > 0) or np.any(a_tol > 0)):
        return None
    act = red.active
    return est.calibration_budget(red.matrix_m_s2, table.position_m[act],
                                  table.direction[act], s_tol[act], a_tol[act])


@dataclass(frozen=True, eq=False)
class Reduction:
    """A reduction matrix for one set of active channels.

    active: (n,) indices of the channels used. matrix_v: (6, n), accel6 = matrix_v @ volts
    (calibration folded in). matrix_m_s2: (6, n), the same on calibrated m/s^2.
    cond: condition number of the weighted G (SI units, rotational columns in m).
    spans: False when the active set cannot resolve six DOF; `reason` says why.
    excluded: the channel indices left out.
    """

    active: np.ndarray
    matrix_v: np.ndarray
    matrix_m_s2: np.ndarray
    cond: float
    rank: int
    spans: bool
    reason: str
    excluded: tuple[int, ...] = ()


def _weights(table: ChannelTable, active: np.ndarray) -> np.ndarray:
    return est.noise_weights(table.noise_density_m_s2_rthz[active])


def _describe_null(vec: np.ndarray) -> str:
    terms = [f"{v:+.3g} {AXES[i]}" for i, v in enumerate(vec) if abs(v) > 1e-6]
    return " ".join(terms) or "(none)"


def build_reduction(table: ChannelTable, excluded: Iterable[int] = (),
                    cond_max: float = 1e6) -> Reduction:
    """The reduction for all channels except `excluded`; never raises (see `spans`).

    cond_max: a set whose condition number exceeds it is treated as not spanning (its
    noise gain would make accel6 meaningless).
    """
    excluded_set = set(excluded)
    ex = tuple(sorted(excluded_set))
    active = np.array([c for c in range(table.n_channels) if c not in excluded_set],
                      dtype=np.int64)
    n = len(active)
    empty = np.zeros((6, n))
    if n < 6:
        return Reduction(active, empty, empty, np.inf, n, False,
                         f"{n} healthy channels cannot resolve 6 DOF (need at least 6)", ex)
    g = geometry_matrix(table.position_m[active], table.direction[active])
    sw = np.sqrt(_weights(table, active))
    gw = g * sw[:, None]
    _, s, vt = np.linalg.svd(gw, full_matrices=False)
    rank = int(np.sum(s > RANK_RTOL * s[0]))
    cond = float(s[0] / s[-1]) if s[-1] > 0 else np.inf
    if rank < 6:
        return Reduction(active, empty, empty, cond, rank, False,
                         f"channels span only {rank} of 6 DOF; unobservable motion: "
                         f"{_describe_null(vt[-1])}", ex)
    if cond > cond_max:
        return Reduction(active, empty, empty, cond, rank, False,
                         f"reduction condition number {cond:.3g} exceeds {cond_max:.3g}", ex)
    p = est.reduction_matrix(table.position_m[active], table.direction[active],
                             _weights(table, active))  # the one the PLC's budget assumes
    matrix_v = p / table.sensitivity_v_per_m_s2[active][None, :]
    return Reduction(active, np.ascontiguousarray(matrix_v), np.ascontiguousarray(p),
                     cond, rank, True, "", ex)


def require_span(red: Reduction, table: ChannelTable) -> Reduction:
    """`red` if it spans six DOF, else SpanError with a message naming the channels."""
    if not red.spans:
        names = ", ".join(table.names[i] for i in red.active)
        raise SpanError(f"sensor set refused: {red.reason} (channels: {names or 'none'})")
    return red


@njit(cache=True)
def reduce_block(volts: np.ndarray, active: np.ndarray, matrix_v: np.ndarray,
                 out: np.ndarray) -> None:
    """out[t, i] = sum_j matrix_v[i, j] volts[t, active[j]] for (B, C) volts, (B, 6) out.

    Excluded channels are skipped, not multiplied by zero, so a NaN on a dead channel never
    reaches accel6. Fixed summation order: the same bytes in give the same bytes out.
    """
    n_t = volts.shape[0]
    n_a = active.shape[0]
    for t in range(n_t):
        for i in range(6):
            acc = 0.0
            for j in range(n_a):
                acc += matrix_v[i, j] * volts[t, active[j]]
            out[t, i] = acc


def prediction_matrix(table: ChannelTable, active: np.ndarray, cond_max: float = 1e6
                      ) -> tuple[np.ndarray, np.ndarray]:
    """What each channel should read, predicted from the OTHER active channels.

    Returns H (C, n_active), V per V: predicted volts of channel c = H[c] @ volts[active]
    (the rigid-body fit of the active channels other than c, projected on c's axis), and
    critical (C,) bool: True where the active channels other than c do not span six DOF,
    so c cannot be checked against them.
    """
    c_all = table.n_channels
    h = np.zeros((c_all, len(active)))
    critical = np.zeros(c_all, dtype=np.bool_)
    g_all = geometry_matrix(table.position_m, table.direction)
    sens = table.sensitivity_v_per_m_s2
    for c in range(c_all):
        others = [i for i in range(c_all) if i != c and i in set(active.tolist())]
        red = build_reduction(table, [i for i in range(c_all) if i not in others], cond_max)
        if not red.spans:
            critical[c] = True
            continue
        row = sens[c] * (g_all[c] @ red.matrix_m_s2) / sens[red.active]  # (n_others,)
        cols = np.searchsorted(active, red.active)
        h[c, cols] = row
    return h, critical
