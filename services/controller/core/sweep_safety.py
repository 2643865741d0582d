"""A sweep's live safety on one tracking estimate over a pass (pure core): the dB bands
around the notched reference (beyond by 5 u, as the line tests), the cross axes (no
reference) against their stated level in dB of the loop's scale (an alarm), and the
legs' stroke and speed from the measured motion (J A / w^2, J A / w). An abort sets the
sweep's abort_cause (the first one stays); an alarm is said once per pass and axis."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from microvib.controller.core.sweep_math import band_status, scale_of
from microvib.controller.core.tracking import Estimate
from microvib.proto.messages import AXES

if TYPE_CHECKING:
    from microvib.controller.core.sweep import Sweep


def judge(sw: Sweep, est: Estimate, ref: np.ndarray, f_hz: float, p: int) -> None:
    """est over pass p at f_hz Hz; ref (6,) complex the window's notched reference, SI."""
    amp, u, r = np.abs(est.phasor), est.u, np.abs(ref)
    for a in sw.cfg.axes:
        band = band_status(amp[a], u[a], r[a], sw.cfg.alarm_db, sw.cfg.abort_db)
        dev = 20 * math.log10(max(amp[a], 1e-300) / max(r[a], 1e-300))
        text = (f"axis {AXES[a]} at {f_hz:.4g} Hz: {dev:+.2f} dB from the reference "
                f"(u {20 * math.log10(1 + u[a] / max(amp[a], 1e-300)):.2g} dB)")
        if band == "abort" and not sw.abort_cause:
            sw.abort_cause = f"abort band +/-{sw.cfg.abort_db:g} dB: {text}"
        elif band == "alarm" and (p, a) not in sw.alarmed:
            sw.alarmed.add((p, a))
            sw.alarms.append(f"alarm band +/-{sw.cfg.alarm_db:g} dB: {text}")
    scale = scale_of(ref, sw.cfg.scale_radius_m) if np.any(ref) else None
    for a in (a for a in range(6) if a not in sw.cfg.axes and scale is not None):
        # a cross axis beyond its stated level (in dB of the loop's scale) by 5 u
        assert scale is not None
        level = scale[a] * 10 ** (sw.cfg.cross_alarm_db / 20)
        if amp[a] - 5.0 * u[a] > level and (p, a) not in sw.alarmed:
            sw.alarmed.add((p, a))
            sw.alarms.append(
                f"cross axis {AXES[a]} at {f_hz:.4g} Hz: "
                f"{20 * math.log10(amp[a] / scale[a]):+.1f} dB of the reference "
                f"(stated level {sw.cfg.cross_alarm_db:g} dB)")
    w = 2 * np.pi * f_hz
    leg = np.abs(sw.cfg.jacobian @ est.phasor) / w**2
    for what, val, lim in (("stroke", leg, sw.cfg.stroke_m),
                           ("speed", leg * w, sw.cfg.speed_m_s)):
        j = int(np.argmax(val))
        if val[j] > lim and not sw.abort_cause:
            unit, k = ("mm", 1e3) if what == "stroke" else ("mm/s", 1e3)
            sw.abort_cause = (f"leg {j + 1} {what} {k * val[j]:.3g} {unit} > limit "
                                f"{k * lim:.3g} {unit} at {f_hz:.4g} Hz")
