"""Drive maths: F0 = H^-1 A per line (regularised), and line results against the targets."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from microvib.proto.messages import AXES, LineResult


@dataclass(frozen=True)
class Inverse:
    """h_inv (L, 6, 6) complex; cond (L,) of H in SI; regularised (L,) bool."""

    h_inv: np.ndarray
    cond: np.ndarray
    regularised: np.ndarray


def regularised_inverse(h: np.ndarray, cond_max: float) -> Inverse:
    """H^-1 per line, or the Tikhonov inverse (H^H H + lam^2 I)^-1 H^H with
    lam = sigma_max / cond_max where cond(H) exceeds cond_max. h (L, 6, 6) complex."""
    u, s, vh = np.linalg.svd(h)
    cond = s[:, 0] / np.maximum(s[:, -1], 1e-300)
    lam = s[:, :1] / cond_max
    reg = cond > cond_max
    s_inv = np.where(reg[:, None], s / (s**2 + lam**2), 1.0 / np.maximum(s, 1e-300))
    h_inv = np.einsum("lji,lj,lkj->lik", vh.conj(), s_inv, u.conj())
    return Inverse(h_inv=h_inv, cond=cond, regularised=reg)


def forces_for(h_inv: np.ndarray, targets_si: np.ndarray) -> np.ndarray:
    """Eq. (14) with errata 10: F0(w_i) = H^-1(w_i) A(w_i); (L, 6) complex, N."""
    result: np.ndarray = np.einsum("lij,lj->li", h_inv, targets_si)
    return result


@dataclass(frozen=True)
class LineEval:
    """Results of one estimate: LineResults (per line, per axis) and the worst status."""

    results: list[LineResult]
    worst: str
    worst_text: str


STATUSES = ("pass", "uncertain", "alarm", "abort")
_RANK = {s: i for i, s in enumerate(STATUSES)}
# A line passes when it is inside the alarm band by COVERAGE_K standard uncertainties
# (95 %); it is out of a band only when beyond it by COVERAGE_FAIL: a false alarm stops a
# qualification run, a run evaluates thousands of axis-windows, and the amplitude of a
# residual in the noise has a Rayleigh tail, P(> k u) = exp(-k^2 / 2): 1 % at k = 3 (a
# false abort on a 0.2 mg line's off-axis residual, measured), 4e-6 at k = 5.
COVERAGE_K = 2.0
COVERAGE_FAIL = 5.0
# An estimate whose standard uncertainty exceeds this many abort bands decides nothing:
# its line is not separated from its neighbours in the window (a harmonic 0.15 Hz from a
# line in a 1 s monitor fit: error 616 % with u 110 % aborted a run whose true error was
# 5.6 %). Uncertain, never alarm or abort; the peak-acceleration and leg limits still hold.
UNDECIDABLE_U_BANDS = 2.0


def worst_status(statuses: list[str]) -> str:
    """The most severe of `statuses` (pass < uncertain < alarm < abort); "pass" if none."""
    return max(statuses, key=_RANK.__getitem__, default="pass")


def line_status(dev_pct: float, u_pct: float, alarm_pct: float, abort_pct: float) -> str:
    """The verdict of one axis at one line from its deviation and standard uncertainty
    (both in % of the reference): abort / alarm when the deviation exceeds the band by
    more than COVERAGE_FAIL u, pass when it stays below the alarm band by COVERAGE_K u,
    uncertain in between (the measurement cannot decide), and uncertain whatever the
    deviation when u exceeds UNDECIDABLE_U_BANDS abort bands."""
    return STATUSES[int(status_rank(np.array(dev_pct), np.array(u_pct), alarm_pct,
                                    abort_pct))]


def status_rank(dev_pct: np.ndarray, u_pct: np.ndarray, alarm_pct: float, abort_pct: float
                ) -> np.ndarray:
    """line_status's rule over arrays: the index into STATUSES of each element."""
    u = np.where(np.isfinite(u_pct), u_pct, np.inf)
    lo, hi = dev_pct - COVERAGE_FAIL * u, dev_pct + COVERAGE_K * u
    rank = np.where(lo > abort_pct, 3, np.where(lo > alarm_pct, 2,
                                                np.where(hi <= alarm_pct, 0, 1)))
    rank = np.where(u > UNDECIDABLE_U_BANDS * abort_pct, 1, rank)
    result: np.ndarray = np.where(np.isfinite(dev_pct), rank, 3)
    return result


def _refs(target_amp: np.ndarray, ref_radius_m: float) -> np.ndarray:
    """Reference amplitude per axis for off-axis residuals of one line, (6,)."""
    t_max, r_max = target_amp[:3].max(), target_amp[3:].max()
    t_ref = t_max if t_max > 0 else r_max * ref_radius_m
    r_ref = r_max if r_max > 0 else t_max / ref_radius_m
    return np.array([t_ref] * 3 + [r_ref] * 3)


@dataclass(frozen=True)
class Bands:
    """alarm_pct, abort_pct: the spec's bands; ref_radius_m converts between kinds."""

    alarm_pct: float
    abort_pct: float
    ref_radius_m: float


def evaluate(freqs_hz: np.ndarray, targets_si: np.ndarray, measured: np.ndarray,
             uncertainty: np.ndarray, bands: Bands, window_s: float = 0.0,
             window_k0: int = -1, window_taper: str = "") -> LineEval:
    """Compare measured phasors (L, 6) with targets (L, 6) (both SI, complex), given the
    standard uncertainty (L, 6) SI of each measured amplitude and the estimate's window
    (window_s long from tick window_k0)."""
    results: list[LineResult] = []
    worst, worst_text = "pass", ""
    for i, f in enumerate(freqs_hz):
        amp_t = np.abs(targets_si[i])
        refs = _refs(amp_t, bands.ref_radius_m)
        for a, axis in enumerate(AXES):
            actual = float(abs(measured[i, a]))
            u = float(uncertainty[i, a])
            err = off = 0.0
            ref = amp_t[a] if amp_t[a] > 0 else refs[a]
            if amp_t[a] > 0:
                err = 100.0 * (actual - amp_t[a]) / amp_t[a]
                dev = abs(err)
            else:
                off = 100.0 * actual / refs[a] if refs[a] > 0 else 0.0
                dev = off
            u_pct = 100.0 * u / ref if ref > 0 else 0.0
            status = line_status(dev, u_pct, bands.alarm_pct, bands.abort_pct)
            if _RANK[status] > _RANK[worst]:
                worst = status
                kind = "error" if amp_t[a] > 0 else "off-axis residual"
                worst_text = (f"line {f:g} Hz axis {axis}: {kind} {dev:.2f} % "
                              f"(u {u_pct:.2g} %)")
            results.append(LineResult(axis=axis, freq_hz=float(f), target=float(amp_t[a]),
                                      actual=actual, phase_rad=float(np.angle(measured[i, a])),
                                      error_pct=float(err), offaxis_pct=float(off),
                                      status=status, uncertainty=u, window_s=window_s,
                                      window_k0=window_k0, window_taper=window_taper))
    return LineEval(results, worst, worst_text)


def verdict(freqs_hz: np.ndarray, targets_si: np.ndarray, measured: np.ndarray,
            uncertainty: np.ndarray, bands: Bands) -> tuple[str, str]:
    """`evaluate`'s worst status and its text, without the LineResults: what a monitor
    window needs, vectorised (at 32 lines `evaluate` takes ~1.4 ms, too long for a 1 ms
    task's block)."""
    amp_t = np.abs(targets_si)
    refs = references(targets_si, bands.ref_radius_m)
    targeted = amp_t > 0
    actual = np.abs(measured)
    with np.errstate(divide="ignore", invalid="ignore"):
        err = np.where(targeted, 100.0 * (actual - amp_t) / np.where(targeted, amp_t, 1.0),
                       0.0)
        off = np.where(~targeted & (refs > 0), 100.0 * actual / np.where(refs > 0, refs, 1.0),
                       0.0)
        dev = np.where(targeted, np.abs(err), off)
        u_pct = np.where(refs > 0, 100.0 * uncertainty / np.where(refs > 0, refs, 1.0), 0.0)
    rank = status_rank(dev, u_pct, bands.alarm_pct, bands.abort_pct)
    first = int(np.argmax(rank))  # row-major: the first line and axis at the worst
    i, a = divmod(first, 6)
    if rank[i, a] == 0:
        return "pass", ""
    kind = "error" if targeted[i, a] else "off-axis residual"
    text = (f"line {float(freqs_hz[i]):g} Hz axis {AXES[a]}: {kind} {float(dev[i, a]):.2f} % "
            f"(u {float(u_pct[i, a]):.2g} %)")
    return STATUSES[int(rank[i, a])], text


def references(targets_si: np.ndarray, ref_radius_m: float) -> np.ndarray:
    """(L, 6) each axis's reference amplitude: its target, or for a zero-target axis the
    off-axis reference of its line (SI)."""
    out = np.zeros(targets_si.shape)
    for i in range(targets_si.shape[0]):
        amp = np.abs(targets_si[i])
        out[i] = np.where(amp > 0, amp, _refs(amp, ref_radius_m))
    return out


def error_excess(targets_si: np.ndarray, measured: np.ndarray, uncertainty: np.ndarray,
                 ref_radius_m: float, k: float = COVERAGE_K) -> np.ndarray:
    """(L, 6): the error |A_meas - A| beyond k standard uncertainties (0 inside them), in %
    of the axis's target (or, for a zero-target axis, of its off-axis reference)."""
    excess = np.maximum(np.abs(measured - targets_si) - k * uncertainty, 0.0)
    result: np.ndarray = 100.0 * excess / references(targets_si, ref_radius_m)
    return result
