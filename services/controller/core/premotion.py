"""Pre-motion checks: what the legs will do, predicted before anything moves.

Before identification the controller knows the rig only through its linear model about O
(PlantInfo.model_m, model_c, model_k; leg forces enter through J^T):
H_model(f) = -w^2 (K + j w C - w^2 M)^-1 J^T, (n, 6, 6) complex, DOF at O per N on a leg.
It is continuous-time and has no amplifier lag: within a few % of the emulated rig, which
the force margin covers. After identification the measured FRF takes its place.

From either FRF this module predicts, per leg, the peak and RMS force, stroke and speed of
- a test's drive, F = H^-1 A per line with the inverse the run uses (drive_prediction);
- the identification's own excitation at the spec's level (ident_prediction): stepped, its
  probe (leg 1 alone at probe_fraction of the level, line by line) and the main pass at
  the amplitudes the probe rule would choose; multisine, its probe's six sub-blocks and the
  main pass at the amplitudes ident.scale_to_limits would choose.
Every violation is a SpecIssue (proto.testspec) with leg, line, predicted value, limit
and source; nothing here refuses by itself, the PLC does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from microvib.controller.core.drive import forces_for, regularised_inverse
from microvib.controller.core.ident import (
    IdentConfig,
    leg_disp_per_n,
    leg_motion_per_n,
    multisine_peak_n,
    multisine_unit,
    scale_to_limits,
)
from microvib.proto.messages import LegLimits, PlantInfo
from microvib.proto.testspec import SpecIssue, check_drive_limits, check_leg_peaks


@dataclass(frozen=True, eq=False)
class RigModel:
    """M, C, K (6, 6) about O in SI (kg, kg m, kg m^2; N s/m ...; N/m ...), J (6, 6)."""

    m: np.ndarray
    c: np.ndarray
    k: np.ndarray
    jac: np.ndarray

    def frf(self, freqs_hz: np.ndarray) -> np.ndarray:
        """H_model (n, 6, 6) complex: acceleration at O (m/s^2, rad/s^2) per N on leg j."""
        w = 2 * np.pi * np.atleast_1d(np.asarray(freqs_hz, float))
        dyn = self.k[None] + 1j * w[:, None, None] * self.c[None] \
            - (w**2)[:, None, None] * self.m[None]
        return -(w**2)[:, None, None] * np.linalg.solve(dyn, np.broadcast_to(
            self.jac.T, dyn.shape))

    def modes(self) -> tuple[np.ndarray, np.ndarray]:
        """Natural frequencies (6,) Hz ascending and modal damping ratios (6,) from
        K phi = w^2 M phi (phi^T M phi = 1): zeta_i = phi_i^T C phi_i / (2 w_i)."""
        w2, phi = scipy.linalg.eigh(self.k, self.m)
        w = np.sqrt(np.maximum(w2, 1e-300))
        zeta = np.einsum("ji,jk,ki->i", phi, self.c, phi) / (2 * w)
        return w / (2 * np.pi), zeta


def rig_model(info: PlantInfo | None, jacobian: np.ndarray) -> RigModel | None:
    """The rig's linear model from its PlantInfo, or None when it states none (or one that
    is not finite, not (6, 6) or not stable)."""
    if info is None:
        return None
    try:
        model = info.model_arrays()
    except ValueError:
        return None
    if model is None:
        return None
    mats = [a.copy() for a in model]
    if not all(np.all(np.isfinite(a)) for a in mats):
        return None
    model = RigModel(*mats, jac=np.asarray(jacobian, float))
    try:
        freqs, _ = model.modes()
    except (np.linalg.LinAlgError, ValueError):
        return None
    return model if np.all(np.isfinite(freqs)) else None


def rig_modes(info: PlantInfo | None, model: RigModel | None, zeta_default: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """(freqs_hz (n,), zetas (n,)) of the rig's modes: the plant's stated modes (damping
    from the model when it has one, else zeta_default), or the model's own; empty if
    neither is known."""
    stated = np.array([x.freq_hz for x in info.modes]) if info is not None else np.zeros(0)
    if model is not None:
        f_model, z_model = model.modes()
        if stated.size == 0:
            return f_model, z_model
        # the plant's modes with the damping of the nearest model mode
        idx = np.abs(f_model[None, :] - stated[:, None]).argmin(axis=1)
        return stated, z_model[idx]
    return stated, np.full(stated.size, zeta_default)


def drive_prediction(freqs_hz: np.ndarray, h: np.ndarray, targets_si: np.ndarray,
                     jacobian: np.ndarray, limits: LegLimits, margin: float,
                     reg_cond_max: float, source: str) -> tuple[list[SpecIssue], dict]:
    """The test's drive from H (L, 6, 6): every limit violation and the prediction
    {"source", "cond" (L,), "regularised" (L,), "peak_force_n" (6,), "rms_force_n" (6,),
    "stroke_m" (6,), "speed_m_s" (6,)} (worst-phase sums over lines, per leg)."""
    inv = regularised_inverse(h, reg_cond_max)
    f0 = forces_for(inv.h_inv, targets_si)
    issues = check_drive_limits(freqs_hz, f0, targets_si, jacobian, limits, margin, source)
    w = 2 * np.pi * np.asarray(freqs_hz, float)
    disp = np.abs((jacobian @ (-targets_si / (w**2)[:, None]).T).T)  # (L, 6) m
    pred = {"source": source, "cond": inv.cond.tolist(), "regularised": inv.regularised.tolist(),
            "peak_force_n": np.abs(f0).sum(axis=0).tolist(),
            "rms_force_n": np.sqrt(0.5 * (np.abs(f0) ** 2).sum(axis=0)).tolist(),
            "stroke_m": disp.sum(axis=0).tolist(),
            "speed_m_s": (disp * w[:, None]).sum(axis=0).tolist()}
    return issues, pred


def _worst(issues: list[SpecIssue], by_line: bool) -> list[SpecIssue]:
    """One issue per (source, quantity, leg[, line]): the largest prediction. by_line for
    the stepped method, whose lines are separate excitations; a multisine's six
    sub-blocks are one excitation in six phase patterns."""
    best: dict[tuple[str, str, int | None, int | None], SpecIssue] = {}
    for iss in issues:
        key = (iss.source, iss.quantity, iss.leg, iss.line if by_line else None)
        if key not in best or (iss.predicted or 0.0) > (best[key].predicted or 0.0):
            best[key] = iss
    return list(best.values())


def _stepped(cfg: IdentConfig, h: np.ndarray, limits: LegLimits, margin: float,
             source: str) -> tuple[list[SpecIssue], dict]:
    """The stepped method's probe and main pass, each line on its own (one sine at a
    time): leg 1 at probe_fraction, then every leg at the probe rule's amplitude."""
    f, jac = cfg.freqs_hz, cfg.jacobian
    w = 2 * np.pi * f
    amp_max = cfg.level * cfg.peak_force_n
    d_per_n = leg_motion_per_n(f, h[:, :, 0], jac)  # (n,) m per N, leg 1 as the probe
    probing = np.isfinite(min(cfg.stroke_m, cfg.max_speed_m_s))
    with np.errstate(divide="ignore", invalid="ignore"):
        lim = np.minimum(cfg.stroke_fraction * cfg.stroke_m / d_per_n,
                         cfg.stroke_fraction * cfg.max_speed_m_s / (d_per_n * w))
    amps = np.minimum(amp_max, np.where(np.isfinite(lim), lim, amp_max)) if probing \
        else np.full(len(f), amp_max)
    passes = [("stepped probe", [0], np.full(len(f), cfg.probe_fraction * amp_max))] \
        if probing else []
    passes.append(("stepped", list(range(6)), amps))
    issues: list[SpecIssue] = []
    worst = {"probe_max_stroke_m": 0.0, "max_stroke_m": 0.0, "max_speed_m_s": 0.0}
    for what, legs, amp in passes:
        for leg in legs:
            for m in range(len(f)):
                force = np.zeros((1, 6), complex)
                force[0, leg] = amp[m]
                disp = jac @ (-(h[m] @ force[0]) / w[m] ** 2)
                issues += check_leg_peaks(f[m:m + 1], force, disp[None], limits, margin,
                                          f"{source}: {what}", "identification",
                                          line_offset=m)
                key = "probe_max_stroke_m" if what.endswith("probe") else "max_stroke_m"
                worst[key] = max(worst[key], float(np.abs(disp).max()))
                if key == "max_stroke_m":
                    worst["max_speed_m_s"] = max(worst["max_speed_m_s"],
                                                 float(np.abs(disp).max() * w[m]))
    return _worst(issues, True), {**worst, "amplitude_n": amps.tolist()}


def _multisine(cfg: IdentConfig, h: np.ndarray, limits: LegLimits, margin: float,
               source: str) -> tuple[list[SpecIssue], dict]:
    """The multisine's probe and main pass, each sub-block all lines at once: peaks are
    the worst-case sum over lines (stroke, speed) and the synthesised peak (force)."""
    f, jac = cfg.freqs_hz, cfg.jacobian
    w2 = (2 * np.pi * f) ** 2
    nw = cfg.base_period_ticks  # peaks over one base period: close enough, and quick
    unit = multisine_unit(f)
    u0 = cfg.level * cfg.peak_force_n / multisine_peak_n(f, unit, cfg.fs, nw)
    amps = np.full(len(f), u0)
    probing = np.isfinite(min(cfg.stroke_m, cfg.max_speed_m_s))
    level_n = cfg.level * cfg.peak_force_n
    passes = [("multisine probe", amps * cfg.probe_fraction, cfg.probe_fraction * level_n)] \
        if probing else []
    peak = level_n
    if probing:
        r = leg_disp_per_n(f, h, unit, jac).max(axis=(0, 2))
        amps = scale_to_limits(f, r, amps, cfg.stroke_fraction * cfg.stroke_m,
                               cfg.stroke_fraction * cfg.max_speed_m_s)
        peak = multisine_peak_n(f, amps[None, :, None] * unit, cfg.fs, nw)
        amps, peak = amps * min(1.0, level_n / max(peak, 1e-12)), min(peak, level_n)
    passes.append(("multisine", amps, peak))
    issues: list[SpecIssue] = []
    pred = {"probe_max_stroke_m": 0.0, "max_stroke_m": 0.0, "max_speed_m_s": 0.0}
    for what, amp, peak in passes:
        x = amp[None, :, None] * unit  # (p, n, leg)
        for p in range(6):
            disp = np.einsum("li,ni->nl", jac, -np.einsum("nij,nj->ni", h, x[p]) / w2[:, None])
            issues += check_leg_peaks(f, x[p], disp, limits, margin, f"{source}: {what}",
                                      "identification", force_peak_n=np.full(6, peak))
            stroke = float(np.abs(disp).sum(axis=0).max())
            key = "probe_max_stroke_m" if what.endswith("probe") else "max_stroke_m"
            pred[key] = max(pred[key], stroke)
            if key == "max_stroke_m":
                speed = float((np.abs(disp) * np.sqrt(w2)[:, None]).sum(axis=0).max())
                pred["max_speed_m_s"] = max(pred["max_speed_m_s"], speed)
    return _worst(issues, False), {**pred, "amplitude_n": amps.tolist(), "peak_force_n": peak}


def ident_prediction(cfg: IdentConfig, method: str, h: np.ndarray, limits: LegLimits,
                     margin: float, source: str) -> tuple[list[SpecIssue], dict]:
    """The identification excitation of cfg (its lines' H (n, 6, 6) from `source`):
    every limit violation of its probe and main pass, and the prediction {"source",
    "method", "probe_max_stroke_m", "max_stroke_m", "max_speed_m_s" (worst leg, worst
    sub-block), "amplitude_n" (n,) the main pass's line amplitudes}."""
    if cfg.jacobian is None:
        return [], {"source": source, "method": method}
    run = _stepped if method == "stepped" else _multisine
    issues, pred = run(cfg, h, limits, margin, source)
    return issues, {"source": source, "method": method, **pred}
