"""A sweep's measured profile, pass by pass: summaries, results messages, the plan.

Per pass and per axis with a reference: the deviation of the measured amplitude from the
reference in dB over the pass (notched points excluded: there the reference was lowered
on purpose), the same away from the rig's modes (outside |f - f_m| <= max(rel f_m, zetas
zeta_m f_m) of every mode), the deviation from the notched reference inside the notched
bands, and the notched bands (contiguous notched points, their deepest notch in dB).
Cross axes: their largest response in dB of the loop's scale. Limit channels (leg
force, response channels): their largest value over the limit ("limit_ratio").

The profile travels as a ResultsMsg per pass (`iteration` = pass index, `final` on the
last): one LineResult per point and axis (target = the notched reference, actual, phase
relative to the drive's sine, status from the dB bands), so the recording's /results
holds it beside the line tests'; the summary as an Event "sweep_pass". While a pass
runs, its new points go out every second (emulated) as ResultsMsg increments (not final,
estimator "sweep live: ..."), for the UI's live view; the pass's complete profile is its
last message (the largest k of that iteration, proto.runfile.read_sweep).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from microvib.controller.core.drive import worst_status
from microvib.controller.core.engine import Plan, PlanAbort, Segment, Wait, Window
from microvib.controller.core.states import Seq
from microvib.controller.core.sweep import Sweep
from microvib.controller.core.sweep_math import band_status
from microvib.controller.core.sweep_points import Point
from microvib.proto.messages import AXES, LineResult
from microvib.proto.sweepspec import NOTCHED_DB

LIVE_CHUNKS = 10  # the live view's increments every 10 plan chunks (1 s emulated)


@dataclass(frozen=True)
class ModeZones:
    """The rig's modes (Hz) and damping ratios; a zone of max(rel, zetas zeta) f_m."""

    freqs_hz: np.ndarray
    zetas: np.ndarray
    rel: float = 0.1
    n_zetas: float = 5.0

    def near(self, f_hz: np.ndarray) -> np.ndarray:
        """(n,) bool: inside some mode's zone."""
        if self.freqs_hz.size == 0:
            return np.zeros(np.shape(f_hz), bool)
        half = np.maximum(self.rel, self.n_zetas * self.zetas) * self.freqs_hz
        d = np.abs(np.asarray(f_hz)[:, None] - self.freqs_hz[None, :])
        out: np.ndarray = (d <= half[None, :]).any(axis=1)
        return out

    def zones(self) -> list[list[float]]:
        half = np.maximum(self.rel, self.n_zetas * self.zetas) * self.freqs_hz
        return [[float(f - h), float(f + h)] for f, h in zip(self.freqs_hz, half, strict=True)]


def _max_abs(x: np.ndarray) -> float | None:
    return float(np.max(np.abs(x))) if x.size else None


def notched_bands(f_hz: np.ndarray, notch: np.ndarray) -> list[dict[str, float]]:
    """Contiguous runs of notched points: lo_hz, hi_hz and the deepest notch (dB < 0)."""
    out, run = [], []
    is_n = 20 * np.log10(np.maximum(notch, 1e-300)) < -NOTCHED_DB
    for i in range(len(f_hz) + 1):
        if i < len(f_hz) and is_n[i]:
            run.append(i)
            continue
        if run:
            fr = f_hz[run]
            out.append({"lo_hz": float(fr.min()), "hi_hz": float(fr.max()),
                        "depth_db": float(20 * np.log10(notch[run].min()))})
            run = []
    return out


def limit_ratios(points: list[Point], names: list[str]) -> dict[str, float]:
    """{limit channel: its largest value / limit over the points} (notching's figure)."""
    if not points or not names:
        return {}
    v = np.array([p.limit_value for p in points]).reshape(len(points), len(names))
    lim = np.array([p.limit for p in points]).reshape(len(points), len(names))
    return {n: float(np.max(v[:, j] / np.maximum(lim[:, j], 1e-300)))
            for j, n in enumerate(names)}


def summarize(points: list[Point], axes: list[int], modes: ModeZones,
              limit_names: list[str] | None = None) -> dict[str, object]:
    """One pass's summary (see the module text); points of that pass in sweep order;
    limit_names: the limit channels of the points' limit_value (their largest ratio to
    the limit, "limit_ratio")."""
    f = np.array([p.f_hz for p in points])
    amp = np.array([np.abs(p.phasor) for p in points]).reshape(len(points), 6)
    ref = np.array([np.abs(p.ref) for p in points]).reshape(len(points), 6)
    scale = np.array([p.scale for p in points]).reshape(len(points), 6)
    notch = np.array([p.notch for p in points])
    force = np.array([p.force_n for p in points]).reshape(len(points), 6)
    notched = 20 * np.log10(np.maximum(notch, 1e-300)) < -NOTCHED_DB
    off = ~modes.near(f) & ~notched
    per_axis: dict[str, object] = {}
    with np.errstate(divide="ignore", invalid="ignore"):
        dev = 20 * np.log10(amp / ref)
        for a in axes:
            per_axis[AXES[a]] = {
                "max_abs_dev_db": _max_abs(dev[~notched, a]),
                "max_abs_dev_db_off_modes": _max_abs(dev[off, a]),
                "max_abs_dev_db_notched": _max_abs(dev[notched, a]),
                "points": len(f)}
        cross = [a for a in range(6) if a not in axes]
        cross_db = {AXES[a]: float(np.max(20 * np.log10(amp[:, a] / scale[:, a])))
                    for a in cross} if len(f) else {}
    return {"axes": per_axis, "notched_bands": notched_bands(f, notch),
            "cross_axis_db": cross_db,
            "max_leg_force_n": force.max(axis=0).tolist() if len(f) else [],
            "f_range_hz": [float(f.min()), float(f.max())] if len(f) else [],
            "limit_ratio": limit_ratios(points, limit_names or []),
            "mode_zones_hz": modes.zones()}


def line_results(points: list[Point], axes: list[int], alarm_db: float, abort_db: float,
                 fs: int) -> list[LineResult]:
    """The profile as LineResults: per point, per axis."""
    out = []
    for p in points:
        for a in range(6):
            amp, ref, u = float(abs(p.phasor[a])), float(abs(p.ref[a])), float(p.u[a])
            if a in axes:
                status = band_status(amp, u, ref, alarm_db, abort_db)
                err, offp = 100.0 * (amp - ref) / ref if ref > 0 else 0.0, 0.0
            else:
                status, err, offp = "pass", 0.0, 100.0 * amp / float(p.scale[a])
            out.append(LineResult(axis=AXES[a], freq_hz=p.f_hz, target=ref, actual=amp,
                                  phase_rad=float(np.angle(p.phasor[a])), error_pct=err,
                                  offaxis_pct=offp, status=status, uncertainty=u,
                                  window_s=(p.kb - p.ka) / fs, window_k0=p.ka,
                                  window_taper="rect"))
    return out


@dataclass
class SweepHooks:
    """What the plan tells the PLC: a pass's profile (pass index, its points, final), an
    event (kind, message, severity, data) and, while a pass runs, its new points (pass
    index, the points since the last call: the live view's)."""

    profile: Callable[[int, list[Point], bool], None]
    event: Callable[[str, str, str, dict[str, object]], None]
    live: Callable[[int, list[Point]], None] | None = None


def _segment(ticks: int, label: str, state: Seq | None, progress: float,
             source: Sweep | None = None, windows: list[Window] | None = None) -> Segment:
    return Segment(np.zeros(0), np.zeros((0, 6), complex), 0, ticks, windows or [], label,
                   state, progress, source)


def _label(sw: Sweep, t: int) -> tuple[str, Seq | None]:
    c = sw.cfg
    if t < c.ramp_ticks:
        return "ramp up", Seq.RAMP_UP
    t -= c.ramp_ticks
    if t < c.settle_ticks:
        return "settle", Seq.RUNNING
    i = min((t - c.settle_ticks) // c.pass_ticks, len(c.passes) - 1)
    if t - c.settle_ticks >= len(c.passes) * c.pass_ticks + c.tail_ticks:
        return "ramp down", Seq.RAMP_DOWN
    f0, f1 = c.passes[i]
    return f"sweep {i + 1}/{len(c.passes)} {f0:g}->{f1:g} Hz", None


def sweep_plan(sw: Sweep, hooks: SweepHooks, chunk_ticks: int) -> Plan:
    """Lays the sweep's timeline out in chunks (progress, states) and, between chunks,
    publishes finished passes and alarms and ends the run on the sweep's abort cause;
    waits for the feedback of the last tick; returns the number of passes published."""
    total, t, done = sw.cfg.total_ticks, 0, 0
    finished = False
    sent = 0  # points handed to the live view
    try:
        while t < total:
            n = min(chunk_ticks, total - t)
            label, state = _label(sw, t)
            yield _segment(n, label, state, t / total, sw if t == 0 else None)
            t += n
            done = _publish(sw, hooks, done, False)
            if hooks.live is not None and (t // chunk_ticks) % LIVE_CHUNKS == 0:
                sent = _live(sw, hooks.live, sent, done)
        end = _segment(1, "sweep end", None, 1.0, windows=[
            Window(0, 1, np.array([sw.cfg.passes[-1][1]]), "sweep_end")])
        hs = yield end
        yield Wait(hs)
        finished = True
        return _publish(sw, hooks, done, True)
    finally:
        if not finished:  # aborted: what was measured still goes out (and is recorded)
            _publish(sw, hooks, done, True, raise_abort=False)


def _live(sw: Sweep, live: Callable[[int, list[Point]], None], sent: int, done: int
          ) -> int:
    """The points since `sent` (in order), pass by pass, of the passes not yet published
    whole (`done`: a pass's complete message is its last); returns the new count."""
    new = [pt for pt in sw.points[sent:] if pt.pass_index >= done]
    for p in sorted({pt.pass_index for pt in new}):
        live(p, [pt for pt in new if pt.pass_index == p])
    return len(sw.points)


def _publish(sw: Sweep, hooks: SweepHooks, done: int, at_end: bool,
             raise_abort: bool = True) -> int:
    for text in sw.alarms:
        hooks.event("alarm", text, "warning", {})
    sw.alarms.clear()
    if sw.abort_cause and raise_abort:
        raise PlanAbort(sw.abort_cause)
    c, n_pass = sw.cfg, len(sw.cfg.passes)
    if not raise_abort:  # aborted: the passes measured so far, the last one final
        todo = [i for i in range(done, n_pass) if any(p.pass_index == i for p in sw.points)]
        for j, i in enumerate(todo):
            hooks.profile(i, [p for p in sw.points if p.pass_index == i], j == len(todo) - 1)
        return n_pass
    while done < n_pass:  # a pass is over once feedback has passed its last tick
        end_k = sw.kb + c.ramp_ticks + c.settle_ticks + (done + 1) * c.pass_ticks + (
            c.tail_ticks if done == n_pass - 1 else 0)
        if not at_end and sw.fed_to < end_k:
            break
        hooks.profile(done, [p for p in sw.points if p.pass_index == done],
                      done == n_pass - 1)
        done += 1
    return done


def pass_status(points: list[Point], axes: list[int], alarm_db: float, abort_db: float
                ) -> str:
    """The worst band status over a pass's points and axes."""
    return worst_status([band_status(float(abs(p.phasor[a])), float(p.u[a]),
                                     float(abs(p.ref[a])), alarm_db, abort_db)
                         for p in points for a in axes])


def db(x: float) -> float:
    return 20 * math.log10(x)
