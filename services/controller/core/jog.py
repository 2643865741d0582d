"""The Jog maintenance procedure: a sine on one leg, with cosine ramps in and out.

A leg check that every rig's maintenance menu has (excite one actuator, watch the response),
and the steady pipeline load of the benchmarks and integration tests.
"""

from __future__ import annotations

import numpy as np

from microvib.controller.core.engine import Plan, Segment


def jog_plan(leg: int, freq_hz: float, amplitude_n: float, duration_ticks: int,
             ramp_ticks: int) -> Plan:
    """leg 1..6; amplitude_n peak force, N; the sine lasts duration_ticks (ramps inside)."""
    coeffs = np.zeros((1, 6), complex)
    coeffs[0, leg - 1] = amplitude_n
    ramp = min(ramp_ticks, max(duration_ticks // 2, 1))
    yield Segment(np.array([freq_hz]), coeffs, ramp, max(duration_ticks - ramp, ramp),
                  label=f"jog leg {leg} {freq_hz:g} Hz", progress=0.0)
    yield Segment(np.zeros(0), np.zeros((0, 6), complex), ramp, ramp,
                  label="jog ramp down", progress=1.0)
    return None
