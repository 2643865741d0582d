"""In-situ calibration of the sensor set from its own redundancy.

A set of C single-axis channels reading a rigid platform measures 6 DOF; the other C - 6
dimensions of every sample are a residual that is zero for a perfect set. A channel's
sensitivity error s_j (relative) and the two tilts t_j1, t_j2 (rad) of its sensing axis
about the perpendiculars e_j1, e_j2 change its reading by

    dy_j = v_j . a_P(j),   v_j = s_j d_j + t_j1 e_j1 + t_j2 e_j2,   a_P(j) = E_j q''

(E_j the point matrix, q'' the 6-DOF acceleration at O), so the residual r = N y (N the
rows spanning the left null space of the noise-weighted geometry matrix) is linear in the
3C parameters p: r = sum_p p_p N B_p q'' with B_p the geometry change per unit parameter.
Motion that excites every DOF (an identification does) lets a least-squares fit of r on
q'' = P y estimate p, with the certificate's tolerances as the prior (a Bayesian linear fit:
where the data say nothing the prior stands, so the estimate is never worse than the
certificate).

Not everything is observable. A parameter change dG = G T (T a 6x6 matrix) is a change of
the 6-DOF frame the set reports in, invisible in the residual: a global scale always, and on
a coplanar layout of triaxial sensors (the paper rig's, z = 0) much more, because the four
z channels (3 DOF: z, rx, ry) have one redundant dimension only. `observability` gives the
rank and what stays unobservable; the estimate's covariance carries it into the budget.

Everything here works on sufficient statistics, the channels' second moments (C, C), so a
streaming accumulator over an identification and a batch over a recording agree.

Linearised: second-order terms (tolerance^2, 2.5e-5 at 5 mrad) are neglected; sensor
position errors are not modelled (they would show up as tilts and scale).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from microvib.proto import estimation as est

PER_CHANNEL = 3  # sensitivity (relative), tilt 1, tilt 2 (rad)
# The least a parameter's posterior std can be, as a fraction of its prior: on the
# simulated sets (5 mrad, 0.5 %; nonlinear plant, identification data) the observable part
# of the estimate erred by 0.4-0.6 % of the prior RMS, 1.7 % at most, while the white-noise
# covariance of a million samples claimed 0.05 %.
MODEL_FLOOR = 0.02


def parameter_rows(position_m: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """(3C, C, 6) B_p: the geometry matrix's change per unit parameter p = 3 j + m of
    channel j: m = 0 its sensitivity (relative), m = 1, 2 the tilts of its axis towards the
    perpendiculars e1, e2 (rad; proto.estimation._perpendiculars)."""
    n = len(position_m)
    e = est.point_matrices(position_m)  # (C, 3, 6)
    e1, e2 = est._perpendiculars(direction)
    rows = np.zeros((PER_CHANNEL * n, n, 6))
    for j in range(n):
        for m_, vec in enumerate((direction[j], e1[j], e2[j])):
            rows[PER_CHANNEL * j + m_, j] = vec @ e[j]
    return rows


def prior_std(sensitivity_tol_rel: np.ndarray, alignment_tol_rad: np.ndarray) -> np.ndarray:
    """(3C,) the parameters' standard deviations stated by the certificate."""
    s = np.asarray(sensitivity_tol_rel, float)
    a = np.asarray(alignment_tol_rad, float)
    result: np.ndarray = np.column_stack([s, a, a]).ravel()
    return result


def residual_operator(position_m: np.ndarray, direction: np.ndarray, weights: np.ndarray
                      ) -> np.ndarray:
    """(C - 6, C) N: r = N y is the part of the calibrated channels y (m/s^2) no rigid
    motion explains, in noise-weighted units (rows orthonormal in the sqrt(W) metric)."""
    sw = np.sqrt(np.asarray(weights, float))
    u, _, _ = np.linalg.svd(est.geometry_matrix(position_m, direction) * sw[:, None])
    result: np.ndarray = u[:, 6:].T * sw[None, :]
    return result


def _design(nmat: np.ndarray, prows: np.ndarray) -> np.ndarray:
    """(3C, C - 6, 6) N B_p: the residual per unit parameter per unit 6-DOF motion."""
    result: np.ndarray = np.einsum("rn,pna->pra", nmat, prows)
    return result


@dataclass(frozen=True)
class Observability:
    """What a fit of the residual can tell about the parameters when every DOF is excited.

    n_params: 3C. rank: how many parameter combinations the residual determines.
    singular (3C,): the singular values of the residual Jacobian, params in units of their
    prior std (relative to the largest). unobservable (3C, 3C - rank): those combinations
    that it does not (unit-prior coordinates, orthonormal). delta_std_prior,
    delta_std_after (6, 6): the std of the reported 6-DOF error per unit motion (row:
    reported axis, column: moving axis; SI, m in rotational columns, 1/m in rotational
    rows) from the prior alone, and after a noise-free calibration (only the unobservable
    part left)."""

    n_params: int
    rank: int
    singular: np.ndarray
    unobservable: np.ndarray
    delta_std_prior: np.ndarray
    delta_std_after: np.ndarray


def error_matrices(reduction_m_s2: np.ndarray, prows: np.ndarray) -> np.ndarray:
    """(3C, 6, 6) P B_p: the reported 6-DOF error per unit parameter per unit motion."""
    result: np.ndarray = np.einsum("an,pnb->pab", reduction_m_s2, prows)
    return result


def observability(position_m: np.ndarray, direction: np.ndarray, weights: np.ndarray,
                  prior: np.ndarray, rtol: float = 1e-9) -> Observability:
    """The structural observability of the set's calibration (all DOF excited equally)."""
    prows = parameter_rows(position_m, direction)
    jac = _design(residual_operator(position_m, direction, weights), prows)
    jac = jac.reshape(len(prows), -1).T * prior[None, :]  # (rows, 3C) unit-prior params
    _, sv, vt = np.linalg.svd(jac)
    rank = int(np.sum(sv > rtol * sv[0])) if sv[0] > 0 else 0
    null = vt[rank:].T
    d = error_matrices(est.reduction_matrix(position_m, direction, weights), prows)
    ds = d * prior[:, None, None]
    before = np.sqrt(np.einsum("pab->ab", ds**2))
    gauge = np.einsum("pk,pab->kab", null, ds)
    after = np.sqrt(np.einsum("kab->ab", gauge**2))
    return Observability(len(prows), rank, sv / sv[0] if sv[0] > 0 else sv, null, before,
                         after)


@dataclass
class ChannelMoments:
    """Running sums of calibrated channels y (m/s^2) for the fit: count, sum (C,) and the
    sum of outer products (C, C). Add blocks in any order and size."""

    n_ticks: int
    total: np.ndarray
    outer: np.ndarray

    @classmethod
    def empty(cls, n_channels: int) -> ChannelMoments:
        return cls(0, np.zeros(n_channels), np.zeros((n_channels, n_channels)))

    def add(self, y: np.ndarray) -> None:
        """Accumulate a block y (B, C) of calibrated channels, m/s^2."""
        self.n_ticks += y.shape[0]
        self.total += y.sum(axis=0)
        self.outer += y.T @ y

    def scatter(self) -> np.ndarray:
        """(C, C) sum of (y - mean)(y - mean)^T over the ticks (the DC removed)."""
        if self.n_ticks == 0:
            return np.zeros_like(self.outer)
        mean = self.total / self.n_ticks
        result: np.ndarray = self.outer - self.n_ticks * np.outer(mean, mean)
        return result


@dataclass(frozen=True, eq=False)
class SensorCalibration:
    """The estimated calibration of a channel set (parameter order: parameter_rows).

    params (3C,): sensitivity errors (relative) and tilts (rad), the posterior mean;
    covariance (3C, 3C): its posterior covariance; prior (3C,): the certificate's std;
    n_ticks: samples used; residual_rms_before, residual_rms_after: RMS of the residual
    per residual dimension and sample before and after the correction (noise-weighted
    m/s^2); determined: how many parameter combinations the data pin down to better than
    a tenth of their prior variance."""

    params: np.ndarray
    covariance: np.ndarray
    prior: np.ndarray
    n_ticks: int
    residual_rms_before: float
    residual_rms_after: float
    determined: int

    @property
    def std(self) -> np.ndarray:
        """(3C,) the posterior standard deviation of each parameter."""
        result: np.ndarray = np.sqrt(np.maximum(np.diag(self.covariance), 0.0))
        return result

    def directions(self, direction: np.ndarray) -> np.ndarray:
        """(C, 3) the sensing axes with the estimated tilts applied (unit vectors)."""
        e1, e2 = est._perpendiculars(direction)
        p = self.params.reshape(-1, PER_CHANNEL)
        d = direction + p[:, 1:2] * e1 + p[:, 2:3] * e2
        result: np.ndarray = d / np.linalg.norm(d, axis=1)[:, None]
        return result

    def sensitivities(self, sensitivity_v_per_m_s2: np.ndarray) -> np.ndarray:
        """(C,) V per m/s^2: the nominal sensitivities with the estimated errors."""
        result: np.ndarray = sensitivity_v_per_m_s2 * (1.0 + self.params[0::PER_CHANNEL])
        return result

    def budget(self, position_m: np.ndarray, direction: np.ndarray, weights: np.ndarray
               ) -> est.CalibrationBudget:
        """The calibration part of the line uncertainty after the correction: the
        remaining error modes (the covariance's eigenvectors) through the corrected
        reduction. direction: the nominal axes (C, 3)."""
        corrected = self.directions(direction)
        p = est.reduction_matrix(position_m, corrected, weights)
        lam, vec = np.linalg.eigh(0.5 * (self.covariance + self.covariance.T))
        keep = lam > 1e-12 * max(float(lam.max()), 1e-300)
        modes = vec[:, keep] * np.sqrt(lam[keep])[None, :]  # (3C, K)
        d = error_matrices(p, parameter_rows(position_m, corrected))  # (3C, 6, 6)
        return est.CalibrationBudget(np.einsum("pk,pab->kab", modes, d))


def estimate(moments: ChannelMoments, position_m: np.ndarray, direction: np.ndarray,
             weights: np.ndarray, prior: np.ndarray, passes: int = 2) -> SensorCalibration:
    """The calibration from the channels' moments (calibrated with the nominal
    sensitivities, nominal axes `direction`), a Bayesian linear least-squares fit of the
    residual on the reported motion with the prior std `prior` (3C,) (0: a parameter held
    at 0). The residual noise is taken as white over the ticks (its variance from the fit);
    the noise in the regressor (the reported motion) is neglected (an identification moves
    the platform 40 dB or more above the sensor noise). The residual N y = N dG q'' is
    exact; the motion q'' is the reduction's: a second pass takes it from the first pass's
    corrected reduction (the nominal one's error, the tolerance, would otherwise enter the
    estimate to second order, times the lever arms: 1e-4 rad at 5 mrad)."""
    y = moments.scatter()
    nmat = residual_operator(position_m, direction, weights)
    dmat = _design(nmat, parameter_rows(position_m, direction))
    regressor = est.reduction_matrix(position_m, direction, weights)
    cal = _fit(y, moments.n_ticks, nmat, dmat, regressor, np.asarray(prior, float))
    for _ in range(passes - 1):
        corrected = est.reduction_matrix(position_m, cal.directions(direction), weights)
        regressor = corrected / (1.0 + cal.params[0::PER_CHANNEL])[None, :]
        cal = _fit(y, moments.n_ticks, nmat, dmat, regressor, np.asarray(prior, float))
    return cal


def _fit(y: np.ndarray, n_ticks: int, nmat: np.ndarray, dmat: np.ndarray,
         regressor: np.ndarray, prior: np.ndarray) -> SensorCalibration:
    """One linear fit: y (C, C) channel scatter, nmat (C - 6, C), dmat (3C, C - 6, 6),
    regressor (6, C): the reported motion per nominal-calibrated channel."""
    s = regressor @ y @ regressor.T  # (6, 6) motion scatter
    r = nmat @ y @ regressor.T  # (C - 6, 6) residual x motion
    rr = float(np.trace(nmat @ y @ nmat.T))
    free = prior > 0
    sd = prior[free]
    a = np.einsum("pra,qrb,ab->pq", dmat[free], dmat[free], s) * np.outer(sd, sd)
    b = np.einsum("pra,ra->p", dmat[free], r) * sd
    rows = max(1, n_ticks * nmat.shape[0])
    var, rss = rr / rows, rr
    x = np.zeros(len(sd))
    for _ in range(3):  # the noise variance from the residual of the fit it weights
        h = np.linalg.inv(a + var * np.eye(len(sd)))
        x = h @ b
        rss = max(rr - 2.0 * x @ b + x @ a @ x, 0.0)
        dof = max(1.0, rows - float(np.trace(h @ a)))
        var = max(rss / dof, 1e-300)
    # the white-noise covariance, floored: what the sample does not average away (the
    # centripetal terms at DC and 2f, the linearisation) limits the estimate, not the noise
    cov_x = var * np.linalg.inv(a + var * np.eye(len(sd))) + MODEL_FLOOR**2 * np.eye(len(sd))
    params = np.zeros(len(prior))
    cov = np.zeros((len(prior), len(prior)))
    params[free] = x * sd
    cov[np.ix_(free, free)] = cov_x * np.outer(sd, sd)
    determined = int(np.sum(np.linalg.eigvalsh(cov_x) < 0.1))
    return SensorCalibration(params, cov, prior, n_ticks, float(np.sqrt(rr / rows)),
                             float(np.sqrt(rss / rows)), determined)
