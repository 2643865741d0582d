"""The test plan: ramp up, settle, optional eq. (15) iterations, dwell, ramp down.

Runs on the Engine like the identification plans. Every demodulation window is tagged
"monitor" so the PLC checks the alarm and abort bands on it as soon as it completes; the
result is one joint fit over the whole dwell (tag "result"). `report(iteration, measured,
uncertainty, final, (ka, kb))` publishes intermediate and final results; `check(forces)`
returns a refusal text when a corrected drive would exceed the actuator limits.

Iteration never trusts noise: the law corrects only the error beyond its random
uncertainty, iterating stops when the error is within the tolerance or inside the noise,
and a step that made the measured error larger is undone (the best forces are kept).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from microvib.controller.core.drive import COVERAGE_K, error_excess, references
from microvib.controller.core.engine import Measurement, Plan, Segment, Wait, Window
from microvib.controller.core.laws import ControlLaw, secant_update
from microvib.controller.core.run_records import total_uncertainty
from microvib.controller.core.states import Seq
from microvib.proto.estimation import CalibrationBudget

Report = Callable[[int, np.ndarray, np.ndarray, bool, tuple[int, int]], None]


@dataclass(frozen=True)
class RunConfig:
    """freqs_hz (L,); targets (L, 6) complex SI; forces (L, 6) complex N (F0);
    h_inv (L, 6, 6) complex; cal_budget: proto.estimation.CalibrationBudget or None. Times in
    ticks; fs the tick rate, Hz."""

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
    cal_budget: CalibrationBudget | None = None
    fs: int = 5000
    taper: str = "hann"
    nuisance_hz: np.ndarray | None = None  # fitted beside the lines (estimation.harmonics)
    # the monitor windows' check fit keeps these of them (engine.Window.check_hz)
    check_hz: np.ndarray | None = None
    # the nuisances of the result-long windows (the dwell's result, the iteration's
    # measurements): a longer window separates nearer products; None: nuisance_hz
    result_nuisance_hz: np.ndarray | None = None

    @property
    def result_nuisances(self) -> np.ndarray | None:
        return self.nuisance_hz if self.result_nuisance_hz is None else self.result_nuisance_hz


class DriveRefused(RuntimeError):
    """A corrected drive would exceed the limits; the PLC aborts with this cause."""


def _seg(cfg: RunConfig, forces: np.ndarray, blend: int, hold: int, label: str,
         n_win: int = 0, offset: int = 0, state: Seq | None = None,
         progress: float | None = None) -> Segment:
    wins = [Window(offset + i * cfg.window_ticks, cfg.window_ticks, cfg.freqs_hz, "monitor",
                   cfg.taper, cfg.nuisance_hz, cfg.check_hz) for i in range(n_win)]
    return Segment(cfg.freqs_hz, forces, blend, hold, wins, label, state, progress)


def _u(cfg: RunConfig, h: Measurement) -> np.ndarray:
    """The reported uncertainty: noise and calibration parts."""
    return total_uncertainty(h.u_noise, h.phasors, cfg.cal_budget)


def _u_random(h: Measurement) -> np.ndarray:
    """What a correction must not chase: the estimate's random (noise) part. The
    calibration part is a fixed bias of the measurement: correcting within it moves the
    true motion no further from the target than leaving it would."""
    result: np.ndarray = np.nan_to_num(h.u_noise, nan=np.inf)
    return result


def _excess(cfg: RunConfig, measured: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(L,) each line's largest error beyond its uncertainty, % of the reference (0:
    inside the noise)."""
    excess: np.ndarray = error_excess(cfg.targets, measured, u, cfg.ref_radius_m,
                                      COVERAGE_K).max(axis=1)
    return excess


def _raw_error(cfg: RunConfig, measured: np.ndarray) -> np.ndarray:
    """(L,) each line's largest error, % of the reference."""
    result: np.ndarray = error_excess(cfg.targets, measured, np.zeros_like(cfg.targets.real),
                                      cfg.ref_radius_m, 0.0).max(axis=1)
    return result


def line_test_plan(cfg: RunConfig, report: Report,
                   check: Callable[[np.ndarray], str | None]) -> Plan:
    """Returns (final measured phasors (L, 6) complex, iterations done)."""
    f = cfg.forces
    yield _seg(cfg, f, cfg.ramp_ticks, cfg.ramp_ticks, "ramp up", state=Seq.RAMP_UP,
               progress=0.0)
    yield _seg(cfg, f, 0, cfg.settle_ticks, "settle", state=Seq.RUNNING, progress=0.1)
    f, done = yield from _iterate(cfg, f, report, check)
    if cfg.online is None:
        final, u, span = yield from _dwell(cfg, f)
    else:
        final, u, span = yield from _online(cfg, f, cfg.online, check)
    report(done, final, u, True, span)
    return final, done


@dataclass
class _State:
    """Per line (L,): the best forces so far, their measurement, its random uncertainty
    and error beyond it, and how many corrections in a row did not help."""

    f: np.ndarray
    fails: np.ndarray
    a: np.ndarray | None = None
    u: np.ndarray | None = None
    excess: np.ndarray | None = None


def _iterate(cfg: RunConfig, f: np.ndarray, report: Report,
             check: Callable[[np.ndarray], str | None]) -> Plan:
    """Eq. (15) steps, line by line (lines are independent in a linear rig).

    A line is corrected while its error is beyond the tolerance and the noise. Each step
    also measures the rig: the FRF is refined along the step by a secant (Broyden) update
    from the measured change of the response, so that where the identified FRF is not
    accurate enough (near a mode, ill-conditioned), the next step uses the rig's real
    response. A step that did not make the line's error smaller is undone; after two such
    in a row the line is left alone. The last step is measured too, so that it can be
    undone. Returns (the forces to dwell with, the steps made)."""
    if cfg.iterations <= 0:
        return f, 0
    w = _result_ticks(cfg)  # as long as the result's window: a short one leaks more
    blend = max(1, cfg.settle_ticks // 2)
    n_lines = len(cfg.freqs_hz)
    h_frf, h_inv = np.linalg.pinv(cfg.h_inv), cfg.h_inv.copy()
    best = _State(f.copy(), fails=np.zeros(n_lines, int))
    done = 0
    for it in range(cfg.iterations + 1):  # the last measurement checks the last step
        seg = Segment(cfg.freqs_hz, f, 0, w, [
            Window(0, w, cfg.freqs_hz, "monitor", cfg.taper, cfg.result_nuisances,
                   cfg.check_hz)],
            f"iteration {it + 1}")
        hs = yield seg
        (h,) = yield Wait(hs)
        report(it, h.phasors, _u(cfg, h), False, (h.ka, h.kb))
        u = _u_random(h)
        if best.a is not None:  # what the last step really did, line by line
            h_frf, h_inv = secant_update(h_frf, h_inv, f - best.f, h.phasors - best.a,
                                         3.0 * np.linalg.norm(u + best.u, axis=1))
        worse = _keep_best(best, f, h.phasors, u, _excess(cfg, h.phasors, u), cfg.targets,
                           1e-2 * cfg.tolerance_pct * references(cfg.targets, cfg.ref_radius_m))
        assert best.a is not None and best.u is not None and best.excess is not None
        f = best.f.copy()  # undo the lines whose last step did not help
        settled = ((best.fails >= 2) | (_raw_error(cfg, best.a) <= cfg.tolerance_pct)
                   | (best.excess <= 0))
        if np.all(settled) or it == cfg.iterations:
            if np.any(worse):
                yield _seg(cfg, f, blend, max(cfg.settle_ticks, blend), "iteration undone")
            break
        step = cfg.law.update(f, best.a, cfg.targets, best.u, h_inv)
        f = _checked(np.where(settled[:, None], f, step), check)
        done = it + 1
        yield _seg(cfg, f, blend, max(cfg.settle_ticks, blend), f"iteration {it + 1} settle")
    return f, done


def _keep_best(best: _State, f: np.ndarray, a: np.ndarray, u: np.ndarray,
               excess: np.ndarray, targets: np.ndarray, tolerance: np.ndarray
               ) -> np.ndarray:
    """Fold a measurement into `best`; returns the lines (L,) it did not improve: the
    line's largest error beyond the noise did not fall, or the step traded it for an
    error on another axis that grew beyond the noise of the two measurements and the
    tolerance (L, 6) SI."""
    if best.a is None:
        best.f, best.a, best.u, best.excess = f.copy(), a.copy(), u.copy(), excess.copy()
        return np.zeros(len(excess), bool)
    assert best.u is not None and best.excess is not None
    grown = np.abs(a - targets) - np.abs(best.a - targets) > np.maximum(
        3.0 * np.hypot(u, best.u), tolerance)
    worse: np.ndarray = (excess >= best.excess) | grown.any(axis=1)
    better = ~worse
    best.f = np.where(better[:, None], f, best.f)
    best.a = np.where(better[:, None], a, best.a)
    best.u = np.where(better[:, None], u, best.u)
    best.excess = np.where(better, excess, best.excess)
    best.fails = np.where(worse, best.fails + 1, 0)
    return worse


def result_window_ticks(dwell_ticks: int, window_ticks: int) -> int:
    """The dwell rounded to whole monitor windows, ticks: the result's window."""
    return max(1, round(dwell_ticks / window_ticks)) * window_ticks


def _result_ticks(cfg: RunConfig) -> int:
    return result_window_ticks(cfg.dwell_ticks, cfg.window_ticks)


DWELL_CHUNK_WINDOWS = 16  # monitor windows per dwell segment


def _dwell(cfg: RunConfig, f: np.ndarray) -> Plan:
    """Monitor windows over the dwell and one joint fit over all of it (the result).

    The dwell goes out in segments of DWELL_CHUNK_WINDOWS monitor windows with the same
    forces (the synthesis runs on unbroken), which the engine pulls one by one as the
    timeline reaches them: a long dwell's windows are not all made in one block."""
    w = cfg.window_ticks
    n_win = _result_ticks(cfg) // w
    chunks = [min(DWELL_CHUNK_WINDOWS, n_win - i) for i in range(0, n_win, DWELL_CHUNK_WINDOWS)]
    first = _seg(cfg, f, 0, chunks[0] * w, "dwell", n_win=chunks[0], progress=0.5)
    first.windows.append(Window(0, n_win * w, cfg.freqs_hz, "result", cfg.taper,
                                cfg.result_nuisances))
    hs = yield first
    done = chunks[0]
    for n in chunks[1:]:
        yield _seg(cfg, f, 0, n * w, "dwell", n_win=n, progress=0.5 + 0.4 * done / n_win)
        done += n
    yield _seg(cfg, np.zeros_like(f), cfg.ramp_ticks, cfg.ramp_ticks, "ramp down",
               state=Seq.RAMP_DOWN, progress=0.9)
    (h,) = yield Wait(hs[-1:])
    return h.phasors, _u(cfg, h), (h.ka, h.kb)


def _online(cfg: RunConfig, f: np.ndarray, law: ControlLaw,
            check: Callable[[np.ndarray], str | None]) -> Plan:
    """Dwell with a guarded correction after every window, line by line as in
    `_iterate` (a line whose error did not fall goes back to its best forces); the last
    window is the result."""
    w = cfg.window_ticks
    blend = max(1, w // 2)
    n_win = max(1, round(cfg.dwell_ticks / (w + blend)))
    h: Measurement | None = None
    best_f, best = f.copy(), np.full(len(cfg.freqs_hz), np.inf)
    for i in range(n_win):
        hs = yield _seg(cfg, f, blend if i else 0, blend + w, f"online {i + 1}/{n_win}",
                        n_win=1, offset=blend, progress=0.5 + 0.4 * i / n_win)
        (h,) = yield Wait(hs)
        u = _u_random(h)
        excess = _excess(cfg, h.phasors, u)
        worse = excess > best
        best = np.where(worse, best, excess)
        best_f = np.where(worse[:, None], best_f, f)
        if i < n_win - 1:
            step = law.update(f, h.phasors, cfg.targets, u, cfg.h_inv)
            f = _checked(np.where(worse[:, None], best_f, step), check)
    yield _seg(cfg, np.zeros_like(f), cfg.ramp_ticks, cfg.ramp_ticks, "ramp down",
               state=Seq.RAMP_DOWN, progress=0.9)
    assert h is not None
    return h.phasors, _u(cfg, h), (h.ka, h.kb)


def _checked(forces: np.ndarray, check: Callable[[np.ndarray], str | None]) -> np.ndarray:
    why = check(forces)
    if why:
        raise DriveRefused(why)
    return forces
