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
    return np.einsum("lij,lj->li", h_inv, targets_si)


@dataclass(frozen=True)
class LineEval:
    """Results of one estimate: LineResults (per line, per axis) and the worst status."""

    results: list[LineResult]
    worst: str
    max_error_pct: float
    max_offaxis_pct: float
    worst_text: str


_RANK = {"pass": 0, "alarm": 1, "abort": 2}


def _refs(target_amp: np.ndarray, ref_radius_m: float) -> np.ndarray:
    """Reference amplitude per axis for off-axis residuals of one line, (6,)."""
    t_max, r_max = target_amp[:3].max(), target_amp[3:].max()
    t_ref = t_max if t_max > 0 else r_max * ref_radius_m
    r_ref = r_max if r_max > 0 else t_max / ref_radius_m
    return np.array([t_ref] * 3 + [r_ref] * 3)


def evaluate(freqs_hz: np.ndarray, targets_si: np.ndarray, measured: np.ndarray,
             alarm_pct: float, abort_pct: float, ref_radius_m: float) -> LineEval:
    """Compare measured phasors (L, 6) with targets (L, 6) (both SI, complex)."""
    results: list[LineResult] = []
    worst, worst_text, max_err, max_off = "pass", "", 0.0, 0.0
    for i, f in enumerate(freqs_hz):
        amp_t = np.abs(targets_si[i])
        refs = _refs(amp_t, ref_radius_m)
        for a, axis in enumerate(AXES):
            actual = float(abs(measured[i, a]))
            err = off = 0.0
            if amp_t[a] > 0:
                err = 100.0 * (actual - amp_t[a]) / amp_t[a]
                dev = abs(err)
                max_err = max(max_err, dev)
            else:
                off = 100.0 * actual / refs[a] if refs[a] > 0 else 0.0
                dev = off
                max_off = max(max_off, off)
            if not np.isfinite(dev):
                dev = np.inf
            status = "abort" if dev > abort_pct else "alarm" if dev > alarm_pct else "pass"
            if _RANK[status] > _RANK[worst]:
                worst = status
                kind = "error" if amp_t[a] > 0 else "off-axis residual"
                worst_text = f"line {f:g} Hz axis {axis}: {kind} {dev:.2f} %"
            results.append(LineResult(axis=axis, freq_hz=float(f), target=float(amp_t[a]),
                                      actual=actual, phase_rad=float(np.angle(measured[i, a])),
                                      error_pct=float(err), offaxis_pct=float(off),
                                      status=status))
    return LineEval(results, worst, max_err, max_off, worst_text)


def max_rel_error_pct(targets_si: np.ndarray, measured: np.ndarray, ref_radius_m: float
                      ) -> float:
    """Largest |A_meas - A| over all axes and lines, in % of the axis's target (or, for a
    zero-target axis, of its off-axis reference): the iteration's tolerance measure."""
    worst = 0.0
    for i in range(targets_si.shape[0]):
        amp = np.abs(targets_si[i])
        ref = np.where(amp > 0, amp, _refs(amp, ref_radius_m))
        worst = max(worst, float(np.max(np.abs(measured[i] - targets_si[i]) / ref)))
    return 100.0 * worst
