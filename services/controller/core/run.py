"""The test plan: ramp up, settle, optional eq. (15) iterations, dwell, ramp down.

Runs on the Engine like the identification plans. Every demodulation window is tagged
"monitor" so the PLC checks the alarm and abort bands on it as soon as it completes.
`report(iteration, measured, final)` publishes intermediate results; `check(forces)`
returns a refusal text when a corrected drive would exceed the actuator limits.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from microvib.controller.core.drive import max_rel_error_pct
from microvib.controller.core.engine import Plan, Segment, Wait, Window
from microvib.controller.core.laws import ControlLaw
from microvib.controller.core.states import Seq


@dataclass(frozen=True)
class RunConfig:
    """freqs_hz (L,); targets (L, 6) complex SI; forces (L, 6) complex N (F0);
    h_inv (L, 6, 6) complex. Times in ticks."""

    freqs_hz: np.ndarray
    targets: np.ndarray
    forces: np.ndarray
    h_inv: np.ndarray
    law: ControlLaw
    iterations: int
    tolerance_pct: float
    online: ControlLaw | None
    ramp_ticks: int
    settle_ticks: int
    dwell_ticks: int
    window_ticks: int
    ref_radius_m: float = 0.15


class DriveRefused(RuntimeError):
    """A corrected drive would exceed the limits; the PLC aborts with this cause."""


def _seg(cfg: RunConfig, forces: np.ndarray, blend: int, hold: int, label: str,
         n_win: int = 0, offset: int = 0, state: Seq | None = None,
         progress: float | None = None) -> Segment:
    wins = [Window(offset + i * cfg.window_ticks, cfg.window_ticks, cfg.freqs_hz, "monitor")
            for i in range(n_win)]
    return Segment(cfg.freqs_hz, forces, blend, hold, wins, label, state, progress)


def test_plan(cfg: RunConfig, report: Callable[[int, np.ndarray, bool], None],
              check: Callable[[np.ndarray], str | None]) -> Plan:
    """Returns (final measured phasors (L, 6) complex, forces used, iterations done)."""
    w = cfg.window_ticks
    f = cfg.forces
    yield _seg(cfg, f, cfg.ramp_ticks, cfg.ramp_ticks, "ramp up", state=Seq.RAMP_UP,
               progress=0.0)
    yield _seg(cfg, f, 0, cfg.settle_ticks, "settle", state=Seq.RUNNING, progress=0.1)
    done = 0
    for it in range(cfg.iterations):
        hs = yield _seg(cfg, f, 0, w, f"iteration {it + 1}", n_win=1)
        (h,) = yield Wait(hs)
        report(it, h.phasors, False)
        if max_rel_error_pct(cfg.targets, h.phasors, cfg.ref_radius_m) <= cfg.tolerance_pct:
            break
        f = _checked(cfg.law.update(f, h.phasors, cfg.targets, cfg.h_inv), check)
        done = it + 1
        blend = max(1, cfg.settle_ticks // 2)
        yield _seg(cfg, f, blend, max(cfg.settle_ticks, blend), f"iteration {it + 1} settle")
    if cfg.online is None:
        n_win = max(1, round(cfg.dwell_ticks / w))
        hs = yield _seg(cfg, f, 0, n_win * w, "dwell", n_win=n_win, progress=0.5)
        yield _seg(cfg, np.zeros_like(f), cfg.ramp_ticks, cfg.ramp_ticks, "ramp down",
                   state=Seq.RAMP_DOWN, progress=0.9)
        yield Wait(hs)
        final = np.mean([h.phasors for h in hs], axis=0)
    else:
        final = yield from _online(cfg, f, cfg.online, check)
    report(done, final, True)
    return final, done


def _online(cfg: RunConfig, f: np.ndarray, law: ControlLaw,
            check: Callable[[np.ndarray], str | None]) -> Plan:
    """Dwell with a correction after every window; the last window is the result."""
    w = cfg.window_ticks
    blend = max(1, w // 2)
    n_win = max(1, round(cfg.dwell_ticks / (w + blend)))
    measured = None
    for i in range(n_win):
        hs = yield _seg(cfg, f, blend if i else 0, blend + w, f"online {i + 1}/{n_win}",
                        n_win=1, offset=blend, progress=0.5 + 0.4 * i / n_win)
        (h,) = yield Wait(hs)
        measured = h.phasors
        if i < n_win - 1:
            f = _checked(law.update(f, measured, cfg.targets, cfg.h_inv), check)
    yield _seg(cfg, np.zeros_like(f), cfg.ramp_ticks, cfg.ramp_ticks, "ramp down",
               state=Seq.RAMP_DOWN, progress=0.9)
    return measured


def _checked(forces: np.ndarray, check: Callable[[np.ndarray], str | None]) -> np.ndarray:
    why = check(forces)
    if why:
        raise DriveRefused(why)
    return forces

