"""The line estimator every service uses: a joint least-squares fit of all lines.

What a line amplitude means is part of the contract: the DAQ's `daq/lines`, the PLC's
monitor, the test results and a hardware vendor's own tools must agree on it, so the
estimator lives here and not in one service.

Model over a window of N ticks k = ka .. ka + N - 1 (n = k - ka), per channel:

    x[k] = sum_l Re(C_l exp(j 2 pi f_l k / fs)) + d0 + d1 u_n,   u_n = (n - (N - 1) / 2) / N

fitted jointly by (optionally Hann-weighted) least squares. C_l is the phasor with the
cosine reference at t = k / fs (k the absolute tick), so |C_l| is the peak amplitude and
arg C_l the phase. The lines need no common whole-period window: incommensurate
frequencies (reaction-wheel and cryocooler harmonics) do not leak into each other, DC and
a linear drift do not leak into the lines. Lines closer than about 1 / T are still
separated, at the price of a larger stated uncertainty (the fit's covariance says by how
much).

The fit is computed from sufficient statistics, so a streaming accumulator (the PLC's
5 kHz task) and a batch array (the DAQ) give the same numbers: per line the projection
P_l = sum w x exp(-j w_l n) (phase relative to the window start), and per channel the
moments sum w x, sum w x u, sum w x^2. The Gram matrix depends only on (frequencies, N,
taper) and is cached.

Uncertainty (standard, GUM type A + B), per line and channel:
- noise: the residual's variance (assumed white over the window) through the fit's
  covariance: Cov = s^2 G^-1 G2 G^-1 (G = A^T W A, G2 = A^T W^2 A), projected on the
  phasor's direction;
- calibration: the channels' sensitivity and alignment tolerances propagated through the
  reduction to 6-DOF (`calibration_budget`, independent error sources).
The total is their root sum of squares. The calibration part of an amplitude is the part of
each error in phase with the line (radial), blended into the whole error where the line
is itself of the order of the error (an off-axis residual).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

TAPERS = ("rect", "hann")
UHZ = 1_000_000  # micro-hertz per hertz: frequencies are exact in uHz on the tick grid


def quantised_hz(freqs_hz: np.ndarray | list[float] | tuple[float, ...]) -> np.ndarray:
    """Frequencies rounded to the micro-hertz grid the PLC's oscillators run on, Hz."""
    return np.round(np.asarray(freqs_hz, dtype=float) * UHZ) / UHZ


def phase_at(freq_hz: float, k: int, fs: int) -> float:
    """2 pi f k / fs reduced modulo 2 pi, exactly for f on the micro-hertz grid, rad.

    The fractional cycles (f_uHz k mod uHz fs) / (uHz fs) in integers (Python's int
    division rounds correctly: the same float as the exact rational's)."""
    period = UHZ * fs
    return 2.0 * np.pi * ((round(freq_hz * UHZ) * int(k)) % period / period)


def anchors(freqs_hz: np.ndarray, k: int, fs: int) -> np.ndarray:
    """exp(j 2 pi f_l k / fs) per line, (L,) complex, exact phase at any tick."""
    return np.exp(1j * np.array([phase_at(float(f), k, fs) for f in freqs_hz]))


INTERMOD_NEAR_HZ = 2.0  # products nearer a line than this are fitted (a Hann main lobe at T >= 1 s)
INTERMOD_MIN_SEP_HZ = 0.5  # ... unless nearer than this to a line (a window of unknown length)
# In a window of T s a product is also fitted down to this many bins (1 / T) from a line or
# any other fitted frequency: there a Hann fit separates them at up to ~3 times the noise
# part of the line's uncertainty (rect: 2.4); nearer, the two cannot be told apart.
INTERMOD_MIN_SEP_BINS = 0.25


def harmonics(freqs_hz: np.ndarray, order: int, f_max_hz: float, products: bool = True,
              window_s: float | None = None) -> np.ndarray:
    """The nonlinear products to fit beside the lines and drop, Hz, sorted, distinct:
    the harmonics 2..order of every line below f_max_hz and, for order >= 2 (and
    `products`), the second-order intermodulation products |f_i +- f_j| of two lines that
    lie within INTERMOD_NEAR_HZ of a line but no nearer than INTERMOD_MIN_SEP_HZ to any
    line (as many as there are lines at most, the nearest to a line first); none that is
    itself a line or a harmonic (to 1 uHz). Given the length of the window the set is
    for (window_s, s; the shortest, for several), the products nearer than
    INTERMOD_MIN_SEP_HZ are fitted too where they lie at least INTERMOD_MIN_SEP_BINS /
    window_s from every line, harmonic and other product (again as many as there are
    lines at most, the nearest first).

    A product is real motion (the hexapod's geometry is not linear: a 2.4 rad/s^2 line at
    5.73 Hz beside a 0.75 mg one at 16.77 Hz moves the platform by 0.58 mrad/s^2 at
    11.04 Hz); left out of the model, a product 0.6 Hz from a 1.7 s window's line leaked
    through the Hann main lobe into it as a 7 % off-axis residual that no drive could
    remove, and one 0.42 Hz from a 1.86 s window's line (198.82 - 5.3742 Hz beside
    193.031 Hz, light rig) as a 26 % one. Farther products reach a line only through
    sidelobes; much nearer ones cannot be told from it: fitted regardless of the window,
    they made the fit degenerate (a product 0.13 Hz from a 1 s window's line beside its
    harmonic: u 770 %, and a false abort)."""
    lines = quantised_hz(freqs_hz)
    cand = quantised_hz([n * f for f in lines for n in range(2, order + 1)])
    cand = np.unique(cand[cand < f_max_hz])
    keep = [f for f in cand if np.min(np.abs(lines - f)) > 1.5e-6]
    if products and order >= 2 and len(lines) > 1:
        near = _near_products(lines, np.array(keep), f_max_hz, INTERMOD_MIN_SEP_HZ)
        keep += near
        if window_s is not None and INTERMOD_MIN_SEP_BINS / window_s < INTERMOD_MIN_SEP_HZ:
            keep += _close_products(lines, np.array(keep), f_max_hz,
                                    INTERMOD_MIN_SEP_BINS / window_s)
    return np.unique(np.array(keep, float))


def _products(lines: np.ndarray, harm: np.ndarray, f_max_hz: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """The sums and differences of two lines in (0.5 Hz, f_max_hz) that are not a harmonic
    (harm) and their distance to the nearest line, Hz, sorted by that distance."""
    i, j = np.triu_indices(len(lines), 1)
    prods = quantised_hz(np.concatenate([lines[i] + lines[j], np.abs(lines[i] - lines[j])]))
    prods = np.unique(prods[(prods > 0.5) & (prods < f_max_hz)])
    prods = np.array([f for f in prods if np.min(np.abs(harm - f), initial=np.inf) > 1.5e-6])
    if not len(prods):
        return prods, prods
    dist = np.min(np.abs(prods[:, None] - lines[None, :]), axis=1)
    order = np.argsort(dist, kind="stable")
    return prods[order], dist[order]


def _near_products(lines: np.ndarray, harm: np.ndarray, f_max_hz: float, min_sep_hz: float
                   ) -> list[float]:
    """The products min_sep_hz .. INTERMOD_NEAR_HZ from a line, as `harmonics` takes them."""
    prods, dist = _products(lines, harm, f_max_hz)
    ok = (dist >= min_sep_hz) & (dist < INTERMOD_NEAR_HZ)
    return [float(f) for f in prods[ok][:len(lines)]]


def _close_products(lines: np.ndarray, fitted: np.ndarray, f_max_hz: float, min_sep_hz: float
                    ) -> list[float]:
    """The products min_sep_hz .. INTERMOD_MIN_SEP_HZ from a line that also lie min_sep_hz
    or more from every fitted frequency (the harmonics and products already taken, and
    each other), nearest to a line first, as many as there are lines at most."""
    prods, dist = _products(lines, fitted, f_max_hz)
    taken: list[float] = []
    for f, d in zip(prods, dist, strict=True):
        others = np.concatenate([fitted, taken])
        if (min_sep_hz <= d < INTERMOD_MIN_SEP_HZ and len(taken) < len(lines)
                and np.min(np.abs(others - f), initial=np.inf) >= min_sep_hz):
            taken.append(float(f))
    return taken


def taper_weights(n_ticks: int, taper: str) -> np.ndarray:
    """(N,) weights: ones ("rect") or 0.5 - 0.5 cos(2 pi n / N) ("hann")."""
    if taper == "rect":
        return np.ones(n_ticks)
    if taper == "hann":
        return 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n_ticks) / n_ticks)
    raise ValueError(f"taper {taper!r}: expected one of {', '.join(TAPERS)}")


def design(freqs_hz: np.ndarray, n_ticks: int, fs: int, rows: slice | None = None
           ) -> np.ndarray:
    """(N, 2L + 2) columns cos(w_l n), -sin(w_l n) per line, then 1 and u_n; `rows` the
    part [start, stop) of them only."""
    n = np.arange(n_ticks)[rows] if rows is not None else np.arange(n_ticks)
    theta = np.outer(n, 2.0 * np.pi * np.asarray(freqs_hz, float) / fs)  # (N, L)
    a = np.empty((len(n), 2 * theta.shape[1] + 2))
    a[:, 0:-2:2] = np.cos(theta)
    a[:, 1:-2:2] = -np.sin(theta)
    a[:, -2] = 1.0
    a[:, -1] = (n - (n_ticks - 1) / 2.0) / n_ticks
    return a


GRAM_CHUNK_TICKS = 65_536  # longer windows: their Gram matrices summed in parts


def _grams(freqs_hz: np.ndarray, n_ticks: int, fs: int, w: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """(G, G2) = (A^T W A, A^T W^2 A) for weights w (N,). A long window's (a 3000 s dwell
    is 15 M ticks: its design matrix alone would take 8 GB at 32 lines) is summed in
    parts of GRAM_CHUNK_TICKS rows, in bounded memory."""
    if n_ticks <= GRAM_CHUNK_TICKS:
        a = design(freqs_hz, n_ticks, fs)
        aw = a * w[:, None]
        return a.T @ aw, aw.T @ aw
    p = 2 * len(freqs_hz) + 2
    g, g2 = np.zeros((p, p)), np.zeros((p, p))
    for start in range(0, n_ticks, GRAM_CHUNK_TICKS):
        rows = slice(start, min(start + GRAM_CHUNK_TICKS, n_ticks))
        a = design(freqs_hz, n_ticks, fs, rows)
        aw = a * w[rows, None]
        g += a.T @ aw
        g2 += aw.T @ aw
    return g, g2


@dataclass(frozen=True, eq=False)
class FitBasis:
    """The fit's fixed part for one (frequencies, window, taper). p = 2L + 2 unknowns.

    g_inv (p, p): G^-1; cov (p, p): G^-1 G2 G^-1 (the covariance per unit noise variance);
    dof: effective residual degrees of freedom; wsum: sum of the weights.
    """

    freqs_hz: np.ndarray
    n_ticks: int
    taper: str
    g_inv: np.ndarray
    cov: np.ndarray
    dof: float
    wsum: float


def _basis(freqs_hz: np.ndarray, n_ticks: int, fs: int, taper: str,
           present: np.ndarray | None) -> FitBasis:
    w = taper_weights(n_ticks, taper)
    if present is not None:
        w = w * present
    g, g2 = _grams(freqs_hz, n_ticks, fs, w)
    # pinv: a window too short to separate two lines gives a singular G; the affected
    # lines then come out with a huge stated uncertainty instead of an exception
    g_inv = np.linalg.pinv(g, rcond=1e-12, hermitian=True)
    cov = g_inv @ g2 @ g_inv
    dof = max(1.0, float(w.sum() - np.trace(g_inv @ g2)))
    return FitBasis(np.asarray(freqs_hz, float), n_ticks, taper, g_inv, cov, dof,
                    float(w.sum()))


@lru_cache(maxsize=256)
def _basis_cached(freqs_key: tuple[float, ...], n_ticks: int, fs: int, taper: str
                  ) -> FitBasis:
    return _basis(np.array(freqs_key), n_ticks, fs, taper, None)


def fit_basis(freqs_hz: np.ndarray, n_ticks: int, fs: int, taper: str = "rect",
              present: np.ndarray | None = None) -> FitBasis:
    """The basis for lines freqs_hz (L,) Hz over n_ticks; `present` (N,) bool marks the
    ticks that were accumulated when some are missing (a lost feedback block)."""
    f = quantised_hz(freqs_hz)
    if present is not None and not np.all(present):
        return _basis(f, n_ticks, fs, taper, present.astype(float))
    return _basis_cached(tuple(float(v) for v in f), int(n_ticks), int(fs), taper)


@dataclass(frozen=True)
class LineFit:
    """A window's estimate. phasors (L, C) complex (cosine reference at t = k / fs);
    u_noise (L, C) standard uncertainty of each amplitude from the residual, same units;
    sigma (C,) residual RMS per sample; dc, drift (C,) (drift: change over the window);
    ka the window's first tick, n_ticks its length, taper its weighting."""

    freqs_hz: np.ndarray
    phasors: np.ndarray
    u_noise: np.ndarray
    sigma: np.ndarray
    dc: np.ndarray
    drift: np.ndarray
    ka: int
    n_ticks: int
    taper: str

    def window_s(self, fs: int) -> float:
        return self.n_ticks / fs


def solve(basis: FitBasis, proj: np.ndarray, moments: np.ndarray, anchor: np.ndarray,
          ka: int) -> LineFit:
    """The fit from sufficient statistics.

    proj (L, C) complex: sum_n w x[n] exp(-j w_l n) (phase relative to the window start);
    moments (3, C): sum w x, sum w x u, sum w x^2; anchor (L,): exp(j 2 pi f_l ka / fs).
    """
    n_lines = proj.shape[0]
    b = np.empty((2 * n_lines + 2, proj.shape[1]))
    b[0:-2:2] = proj.real
    b[1:-2:2] = proj.imag
    b[-2], b[-1] = moments[0], moments[1]
    theta = basis.g_inv @ b  # (p, C)
    rss = np.maximum(moments[2] - np.einsum("pc,pc->c", theta, b), 0.0)
    var = rss / basis.dof  # residual variance per (unit-weight) sample
    rel = theta[0:-2:2] + 1j * theta[1:-2:2]  # (L, C), relative to the window start
    u2 = _radial_variance(basis.cov, rel) * var[None, :]
    return LineFit(basis.freqs_hz, rel * np.conj(anchor)[:, None], np.sqrt(u2),
                   np.sqrt(var), theta[-2], theta[-1], ka, basis.n_ticks, basis.taper)


def _radial_variance(cov: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """Variance of |C_l| per unit noise variance: the covariance of (Re, Im) projected on
    the phasor's direction (its mean over directions when the phasor is ~0). (L, C)."""
    ia = np.arange(0, cov.shape[0] - 2, 2)
    caa, cbb, cab = cov[ia, ia], cov[ia + 1, ia + 1], cov[ia, ia + 1]
    mag = np.abs(rel)
    with np.errstate(invalid="ignore", divide="ignore"):
        ca, sa = rel.real / mag, rel.imag / mag
    radial = caa[:, None] * ca**2 + cbb[:, None] * sa**2 + 2 * cab[:, None] * ca * sa
    mean = 0.5 * (caa + cbb)[:, None] * np.ones_like(mag)
    result: np.ndarray = np.where(mag > 0, radial, mean)
    return result


@lru_cache(maxsize=32)
def _projector(freqs_key: tuple[float, ...], n_ticks: int, fs: int, taper: str
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(L + 2, N) rows w exp(-j w_l n), w and w u_n, and the weights (N,): what the batch
    statistics multiply the data by (the DAQ fits the same lines and window 5 times a
    second: computed once)."""
    n = np.arange(n_ticks)
    w = taper_weights(n_ticks, taper)
    u = (n - (n_ticks - 1) / 2.0) / n_ticks
    e = np.exp(-1j * np.outer(2.0 * np.pi * np.array(freqs_key) / fs, n)) * w[None, :]
    return e, np.stack([w, w * u]), w


def statistics(x: np.ndarray, k_start: int, freqs_hz: np.ndarray, fs: int,
               taper: str = "rect") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Batch sufficient statistics of x (N, C) whose row n is tick k_start + n:
    (proj (L, C), moments (3, C), anchor (L,)), as the streaming accumulator builds them."""
    f = quantised_hz(freqs_hz)
    e, wu, w = _projector(tuple(float(v) for v in f), x.shape[0], int(fs), taper)
    moments = np.concatenate([wu @ x, np.einsum("n,nc,nc->c", w, x, x)[None, :]])
    return e @ x, moments, anchors(f, k_start, fs)


def fit_lines(x: np.ndarray, k_start: int, freqs_hz: np.ndarray, fs: int,
              taper: str = "rect") -> LineFit:
    """The joint fit of lines freqs_hz (L,) Hz to x (N, C), row n at tick k_start + n."""
    proj, moments, anchor = statistics(x, k_start, freqs_hz, fs, taper)
    return solve(fit_basis(freqs_hz, x.shape[0], fs, taper), proj, moments, anchor, k_start)


# --- reduction and the calibration part of the budget ---------------------------------------


def geometry_matrix(position_m: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """G (n, 6): channel reading per 6-DOF acceleration at O, row [d, r x d] (m for the
    rotational columns: rad/s^2 -> m/s^2)."""
    return np.hstack([direction, np.cross(position_m, direction)])


def point_matrices(position_m: np.ndarray) -> np.ndarray:
    """E (n, 3, 6): acceleration vector at each channel's point per 6-DOF acceleration at O
    (a_P = a_O + alpha x r, the small-motion kinematics)."""
    n = position_m.shape[0]
    e = np.zeros((n, 3, 6))
    e[:, :, :3] = np.eye(3)
    rx, ry, rz = position_m[:, 0], position_m[:, 1], position_m[:, 2]
    # alpha x r = -[r]x alpha
    e[:, 0, 4], e[:, 0, 5] = rz, -ry
    e[:, 1, 3], e[:, 1, 5] = -rz, rx
    e[:, 2, 3], e[:, 2, 4] = ry, -rx
    return e


@dataclass(frozen=True, eq=False)
class CalibrationBudget:
    """The calibration part of the line uncertainty as K independent error sources.

    Source k is a unit-variance random number e_k times an error of the reported 6-DOF
    phasor, matrices[k] @ C (C the 6-DOF phasor at O): matrices (K, 6, 6) real, SI (m in
    the rotational columns, 1/m in the rotational rows). For independent channel errors
    (`calibration_budget`) each is one channel's: its sensitivity error (std s_j,
    relative) gives s_j y_j, y_j = G_j C its reading; each of the two tilts of its axis
    (std t_j, rad) gives t_j (e_m . a_P), e_m perpendicular to the axis, a_P = E_j C its
    point's acceleration; either reaches accel6 through the reduction's column j. After an
    in-situ calibration (proto.selfcal) the sources are the estimate's remaining error
    modes, each spanning several channels."""

    matrices: np.ndarray

    def uncertainty(self, phasors: np.ndarray) -> np.ndarray:
        """(L, 6) standard uncertainty of each amplitude |C_i| for phasors (L, 6).

        The amplitude moves with the part of each error in phase with C_i (radial);
        where |C_i| is itself of the order of the error (an off-axis residual), with the
        whole error: the two are blended by (u_full / |C_i|)^2."""
        err = np.einsum("kab,lb->lak", self.matrices, phasors)  # (L, 6, K) complex
        full = np.einsum("lak->la", np.abs(err) ** 2)  # (L, 6)
        mag = np.abs(phasors)
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = np.where(mag > 0, np.conj(phasors) / mag, 0.0)  # (L, 6)
        radial = np.einsum("lak->la", (err * unit[:, :, None]).real ** 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            blend = np.where(mag > 0, np.minimum(1.0, full / mag**2), 1.0)
        result: np.ndarray = np.sqrt(np.maximum(radial + blend * (full - radial), 0.0))
        return result


def _perpendiculars(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (n, 3) each, perpendicular to each unit direction and each other."""
    helper = np.where(np.abs(direction[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(direction, helper)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    return e1, np.cross(direction, e1)


def calibration_budget(reduction_m_s2: np.ndarray, position_m: np.ndarray,
                       direction: np.ndarray, sensitivity_tol_rel: np.ndarray,
                       alignment_tol_rad: np.ndarray) -> CalibrationBudget:
    """The budget of a reduction P (6, n) (accel6 = P @ calibrated channels) over the
    channels j (rows of position/direction/tolerances): independent sensitivity errors
    and tilts of each sensing axis (a small rotation phi moves the reading by
    phi . (d x a_P), i.e. by the point's acceleration along the two perpendiculars)."""
    g = geometry_matrix(position_m, direction)  # (n, 6)
    e = point_matrices(position_m)  # (n, 3, 6)
    e1, e2 = _perpendiculars(direction)
    s = np.asarray(sensitivity_tol_rel, float)[:, None]
    t = np.asarray(alignment_tol_rad, float)[:, None]
    sources = np.concatenate([s * g, t * np.einsum("jk,jka->ja", e1, e),
                              t * np.einsum("jk,jka->ja", e2, e)])  # (3n, 6)
    mixing = np.concatenate([reduction_m_s2] * 3, axis=1)  # (6, 3n)
    return CalibrationBudget(np.einsum("ak,kb->kab", mixing, sources))


def noise_weights(noise_density_m_s2_rthz: np.ndarray) -> np.ndarray:
    """(n,) least-squares weights of the channels, 1 / density^2 normalised to mean 1, or
    ones when a density is unknown (0)."""
    nd = np.asarray(noise_density_m_s2_rthz, float)
    if len(nd) and np.all(nd > 0):
        w = 1.0 / nd**2
        result: np.ndarray = w / w.mean()
        return result
    return np.ones(len(nd))


def reduction_matrix(position_m: np.ndarray, direction: np.ndarray,
                     weights: np.ndarray) -> np.ndarray:
    """P (6, n): the weighted least-squares reduction pinv(sqrt(W) G) sqrt(W) on calibrated
    channels (m/s^2 -> 6-DOF). weights (n,) e.g. 1 / noise density^2."""
    sw = np.sqrt(weights)
    u, s, vt = np.linalg.svd(geometry_matrix(position_m, direction) * sw[:, None],
                             full_matrices=False)
    result: np.ndarray = (vt.T / s) @ u.T * sw[None, :]
    return result
