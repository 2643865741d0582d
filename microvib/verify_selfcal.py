"""`microvib verify --selfcal`: what an in-situ calibration of the sensor set changes.

For each case, the sensor set's calibration is estimated from the case's identification
recording (its raw channels, proto.selfcal), then the test's lines are estimated again from
the test recording's raw channels with the corrected axes and sensitivities (the
independent reduction and fit of verification.py) and checked against the recorded truth,
with the uncertainty the correction leaves: the fit's noise part (the stated u without its
calibration part) and the calibration's remaining error modes.

This measures the measurement, not the motion: the drive of these runs came from the FRF
the uncorrected pipeline identified, so the delivered motion is as it was; a pipeline with
the correction would drive (and iterate) towards what the corrected estimate says, so the
corrected estimate's error against the truth is what its motion error would be.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from microvib import verification as ver
from microvib.proto import estimation as est
from microvib.proto import messages as m
from microvib.proto import selfcal

CHUNK_TICKS = 200_000


@dataclass(frozen=True)
class ChannelSet:
    """The recorded channel table: positions (C, 3) m, nominal axes (C, 3), nominal
    sensitivities (C,) V/(m/s^2), noise densities (C,), tolerances (C,) each."""

    position_m: np.ndarray
    direction: np.ndarray
    sensitivity: np.ndarray
    noise_density: np.ndarray
    sensitivity_tol_rel: np.ndarray
    alignment_tol_rad: np.ndarray

    @property
    def weights(self) -> np.ndarray:
        return est.noise_weights(self.noise_density)

    @property
    def prior(self) -> np.ndarray:
        return selfcal.prior_std(self.sensitivity_tol_rel, self.alignment_tol_rad)


def identification_of(paths: list[Path]) -> Path | None:
    """The latest identification recording among `paths` (oldest first), if any."""
    found = []
    for path in paths:
        with h5py.File(path, "r", swmr=True) as f:
            meta = json.loads(f.attrs.get("metadata_json", "{}"))
        if meta.get("kind") == "identification":
            found.append(path)
    return found[-1] if found else None


def calibrate(path: Path) -> tuple[selfcal.SensorCalibration, ChannelSet]:
    """The sensor set's calibration from a recording's raw channels (read in parts)."""
    with h5py.File(path, "r", swmr=True) as f:
        ch = f["channels"]
        chans = ChannelSet(ch["position_m"][:], ch["direction"][:],
                           ch["sensitivity_v_per_m_s2"][:], ch["noise_density_m_s2_rthz"][:],
                           ch["sensitivity_tol_rel"][:], ch["alignment_tol_rad"][:])
        volts = f["sensors/volts"]
        moments = selfcal.ChannelMoments.empty(len(chans.sensitivity))
        for start in range(0, volts.shape[0], CHUNK_TICKS):
            moments.add(volts[start:start + CHUNK_TICKS] / chans.sensitivity[None, :])
    cal = selfcal.estimate(moments, chans.position_m, chans.direction, chans.weights,
                           chans.prior)
    return cal, chans


def recheck(results: list[m.LineResult], rec: dict[str, np.ndarray],
            cal: selfcal.SensorCalibration, chans: ChannelSet) -> list[ver.LineCheck]:
    """The run's lines estimated again with the corrected channels: one LineCheck per
    axis, `reported` the corrected estimate, `u` its uncertainty after the correction."""
    freqs = np.array(sorted({r.freq_hz for r in results}))
    ka, n = results[0].window_k0, round(results[0].window_s * ver.FS)
    taper = results[0].window_taper or "rect"
    nominal, truth = ver.line_truths(rec, freqs, ka, n, taper)
    corrected_rec = dict(rec, direction=cal.directions(chans.direction),
                         sensitivity=cal.sensitivities(chans.sensitivity))
    corrected, _ = ver.line_truths(corrected_rec, freqs, ka, n, taper)
    p0 = est.reduction_matrix(chans.position_m, chans.direction, chans.weights)
    prior_budget = est.calibration_budget(p0, chans.position_m, chans.direction,
                                          chans.sensitivity_tol_rel, chans.alignment_tol_rad)
    u_cal_before = prior_budget.uncertainty(nominal)
    u_cal_after = cal.budget(chans.position_m, chans.direction, chans.weights
                             ).uncertainty(corrected)
    by_f = {f: i for i, f in enumerate(freqs)}
    targets = np.zeros((len(freqs), 6))
    for r in results:
        targets[by_f[r.freq_hz], ver.AXES.index(r.axis)] = r.target
    out = []
    for r in results:
        i, a = by_f[r.freq_hz], ver.AXES.index(r.axis)
        u_noise = np.sqrt(max(r.uncertainty**2 - u_cal_before[i, a] ** 2, 0.0))
        u = float(np.hypot(u_noise, u_cal_after[i, a]))
        out.append(ver.LineCheck(float(freqs[i]), r.axis, r.target, abs(corrected[i, a]), u,
                                 abs(corrected[i, a]), abs(truth[i, a]), r.status,
                                 ver._ref(targets[i], a)))
    return out


def _measurement(lines: list[ver.LineCheck]) -> dict[str, float]:
    """Lines at least 20 u above their u: the share whose estimate is within 1 % of the
    reference from the truth, the largest such error, and how many there are."""
    strong = [c for c in lines if c.ref >= 20 * c.u]
    err = np.array([100 * abs(c.reported - c.truth) / c.ref for c in strong])
    return {"n": len(strong), "frac_le_1pct": float(np.mean(err <= 1.0)) if len(err) else 0.0,
            "max_pct": float(err.max()) if len(err) else 0.0,
            "n_3u_le_1pct": int(sum(300 * c.u <= c.ref for c in lines))}


def figures(before: list[ver.LineCheck], after: list[ver.LineCheck]) -> dict[str, object]:
    """The measurement before and after the correction (the same axes, in order): target
    axes and off-axis axes apart; the honesty of the new u (share beyond 2 u)."""
    out: dict[str, object] = {}
    for kind, keep in (("targets", lambda c: c.target > 0), ("offaxis", lambda c: c.target == 0)):
        out[kind] = {"before": _measurement([c for c in before if keep(c)]),
                     "after": _measurement([c for c in after if keep(c)])}
    z = np.array([c.z for c in after])
    out["after_frac_beyond_2u"] = float(np.mean(z > 2)) if len(z) else 0.0
    out["after_frac_beyond_3u"] = float(np.mean(z > 3)) if len(z) else 0.0
    ratio = [c2.u / c1.u for c1, c2 in zip(before, after, strict=True) if c1.u > 0]
    out["u_after_over_before_median"] = float(np.median(ratio)) if ratio else 0.0
    return out
