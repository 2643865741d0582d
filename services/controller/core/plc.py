"""The emulated Beckhoff PLC: state machines, sequencer, plans, safety (pure core).

The shell calls, from one thread and between blocks: configure(), command(), feedback(),
feedback_missing(), fault(), drive(), snapshot(), take_outbox(). Time is the tick k only.
Commands are in `commands.py` (mixed in); this module holds the cyclic part and safety.

Safety: a run that crosses an abort band (evaluated on every demodulation window after
the settle), a peak acceleration over its limit, a force over the actuator's peak, an
invalid measurement, or feedback missing for watchdog_s (or the credit window if longer) is
aborted: a fast cosine ramp to zero, then ABORTED with its cause (Event and RunDoc stop).
Shell faults and the emergency stop do the same and latch FAULT until Reset.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Callable

import numpy as np

from microvib.controller.core import kernels as K
from microvib.controller.core.commands import CommandsMixin
from microvib.controller.core.engine import Engine, Measurement, PlanAbort
from microvib.controller.core.frf import Frf
from microvib.controller.core.line_test import DriveRefused
from microvib.controller.core.run_records import (
    Run,
    channel_budget,
    evaluate_run,
    results_msg,
    run_uid,
    run_verdict,
    start_doc,
    stop_doc,
    total_uncertainty,
)
from microvib.controller.core.settings import PlcSettings
from microvib.controller.core.states import Io, Runtime, Seq, is_active, transition
from microvib.proto.codec import content_hash
from microvib.proto.estimation import CalibrationBudget
from microvib.proto.messages import AXES, Event, PlantInfo, Severity
from microvib.proto.sweepspec import AnySpec

_SEVERITY = {Seq.DONE: 0, Seq.ABORTED: 1, Seq.FAULT: 2}


def _plain(obj: object) -> object:
    """Event data as plain builtins (numpy scalars and arrays as numbers and lists): the
    events ring is replied as it is."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic | np.ndarray):
        return obj.tolist()
    return obj if obj is None or isinstance(obj, str | int | float | bool) else str(obj)
@dataclasses.dataclass(frozen=True, slots=True)
class PlcSnapshot:
    """What the PLC shows outside (ControllerStatus, GetStatus): states and progress."""

    runtime_state: Runtime
    io_state: Io
    sequencer_state: Seq
    test_name: str
    phase: str
    progress: float
    fault_cause: str
    counters: dict[str, int]

    def as_data(self) -> dict[str, object]:
        """JSON-like, as GetStatus replies carry it (states by name)."""
        return {**dataclasses.asdict(self), "runtime_state": self.runtime_state.value,
                "io_state": self.io_state.value, "sequencer_state": self.sequencer_state.value}


class Plc(CommandsMixin):
    """The PLC core. block_ticks B; tick_rate_hz fs."""

    def __init__(self, settings: PlcSettings, block_ticks: int, tick_rate_hz: int = 5000,
                 uid_source: Callable[[str, int, int], str] = run_uid) -> None:
        """uid_source(test name, run counter, tick) -> run uid: deterministic by default
        (tests); the shell passes a time-based one so that uids never repeat."""
        self.settings = settings
        self._uid_source = uid_source
        self.block_ticks = int(block_ticks)
        self.fs = int(tick_rate_hz)
        self.runtime, self.io, self.seq = Runtime.CONFIG, Io.INIT, Seq.IDLE
        self.engine = Engine(self.fs)
        self._to_judge: deque[tuple[Run, Measurement]] = deque()  # monitor windows
        self.info: PlantInfo | None = None
        self.jacobian = np.eye(6)
        self.cal_budget: CalibrationBudget | None = None
        self.spec: AnySpec | None = None
        self.spec_json = ""  # the loaded spec as JSON, "" when none
        # The events log: the controller's last events, kept here so that every UI (and a
        # reloaded page) gets the same log back with GetLog.
        self.event_log: deque[dict[str, object]] = deque(maxlen=settings.event_log_size)
        self.event_seq = 0
        self.frf: Frf | None = None  # always one of the present plant (plant_id)
        self.plant_id = ""  # "<plant/info content hash>/<plant session seen here>"
        self.frf_invalidated = ""  # why the last FRF was dropped (a plant change)
        self._plant_sessions = 0
        self.run: Run | None = None
        self.outbox: list[object] = []
        self.counters: dict[str, int] = dict.fromkeys(
            ("blocks_in", "blocks_out", "feedback_missing", "feedback_invalid", "windows",
             "aborts", "faults", "alarms", "commands", "refused", "runs"), 0)
        self.k_next = 0
        self.fb_end: int | None = None
        self.io_hold = ""  # why the shell holds the outputs at SAFEOP (rest_check); "" none
        self.fault_cause = ""
        self.phase, self.progress = "", 0.0
        self.pending: tuple[Seq, str, str] | None = None
        self.peak_limit = np.full(6, np.inf)
        self._peaks = np.zeros(6)
        self._run_counter = 0

    # --- state helpers -------------------------------------------------------------------
    def _emit(self, msg: object) -> None:
        self.outbox.append(msg)
        if isinstance(msg, Event):
            self.event_seq += 1
            self.event_log.append({"seq": self.event_seq, "k": msg.k, "source": msg.source,
                                   "kind": msg.kind, "message": msg.message,
                                   "severity": msg.severity, "data": _plain(msg.data)})

    def _event(self, k: int, kind: str, message: str, severity: Severity = "info",
               source: str = "controller", **data: object) -> None:
        # numpy scalars do not encode: an event's data is plain JSON-like values
        plain = {key: v.item() if isinstance(v, np.generic) else v for key, v in data.items()}
        self._emit(Event(k=k, source=source, kind=kind,
                         message=message, severity=severity, data=plain))

    def _seq_to(self, target: Seq, k: int, reason: str = "") -> None:
        if target != self.seq:
            self._emit(transition(self.seq, target, k, reason))
            self.seq = target

    def _io_to(self, target: Io, k: int, reason: str = "") -> None:
        if target != self.io:
            self._emit(transition(self.io, target, k, reason))
            self.io = target

    def _rt_to(self, target: Runtime, k: int, reason: str = "") -> None:
        if target != self.runtime:
            self._emit(transition(self.runtime, target, k, reason))
            self.runtime = target

    def _idle_state(self) -> Seq:
        ok = self.spec is not None and self.frf is not None and not self.frf.covers(
            self.spec.freqs_hz())
        return Seq.READY if ok else Seq.IDLE

    def _not_ready_because(self, kind: str, k: int) -> str:
        """Why an identification with a test loaded does not end READY ("" if it does):
        an event and the transition's reason say so, never IDLE silently."""
        if kind != "identification" or self.spec is None or self._idle_state() == Seq.READY:
            return ""
        freqs = self.spec.freqs_hz()
        missing = freqs[self.frf.covers(freqs)] if self.frf is not None else freqs
        why = (f"the FRF does not cover the test's lines at "
               f"{', '.join(f'{f:g}' for f in missing)} Hz")
        self._event(k, "not_ready", f"test {self.spec.name} not READY: {why}", "warning",
                    missing_hz=[float(f) for f in missing])
        return f"; not READY: {why}"

    # --- plant description ---------------------------------------------------------------
    def configure(self, info: PlantInfo) -> None:
        """The plant described itself: CONFIG -> RUN, INIT -> PREOP (outputs still zero)."""
        k = self.k_next
        try:
            jac = info.jacobian_array()
        except ValueError:
            jac = np.full((6, 6), np.nan)
        if not np.all(np.isfinite(jac)) or abs(np.linalg.det(jac)) < 1e-12:
            self._event(k, "config_refused", "plant info: jacobian missing, not finite or "
                        "singular", "error")
            return
        # Every description is a new plant session (the shell asks again only after the
        # plant's token came back): a restarted plant is a changed plant, even if it says
        # the same, as its FRF may no longer hold.
        self._plant_sessions += 1
        self.plant_id = f"{content_hash(info)}/{self._plant_sessions}"
        if is_active(self.seq):
            self.fault("plant changed since identification: plant re-configured during a "
                       "run", k)
        if self.frf is not None and self.frf.plant_id != self.plant_id:
            self.frf_invalidated = (f"plant changed since identification (FRF of plant "
                                    f"{self.frf.plant_id}, plant now {self.plant_id}): "
                                    "its FRF and predicted limits no longer hold")
            self.frf = None
            self._event(k, "frf_invalidated", self.frf_invalidated + "; Identify again",
                        "warning", plant_id=self.plant_id)
            if self.seq == Seq.READY:
                self._seq_to(Seq.IDLE, k, "plant changed since identification: Identify "
                             "again")
        self.info, self.jacobian = info, jac.copy()
        self.cal_budget = channel_budget(info.channels)
        self._rt_to(Runtime.RUN, k, f"plant {info.rig} ({info.kind}) configured")
        if self.io != Io.INIT:
            self._io_to(Io.INIT, k, "re-configuration")
        self._io_to(Io.PREOP, k, "plant described")

    def shutdown(self, k: int) -> None:
        """Ramp down whatever moves and stop the runtime (RUN -> STOP)."""
        if is_active(self.seq):
            self._abort("controller shutdown", Seq.ABORTED, "abort", k)
        self._rt_to(Runtime.STOP, k, "shutdown")

    # --- the cyclic task -----------------------------------------------------------------
    def drive(self, k0: int, out: np.ndarray) -> None:
        """Leg forces (B, 6) N for ticks [k0, k0 + B) into out; zeros unless IO is OP."""
        self.counters["blocks_out"] += 1
        self.k_next = k0
        self._judge_one(k0)
        if self.io == Io.PREOP:
            self._io_to(Io.SAFEOP, k0, "process data running")
        self._watchdog(k0)
        try:
            self.engine.advance(k0 + out.shape[0], k0)
        except DriveRefused as exc:
            self._abort(f"force saturation: {exc}", Seq.ABORTED, "abort", k0)
        except PlanAbort as exc:  # the plan's own safety (a sweep's bands and leg limits)
            self._abort(str(exc), Seq.ABORTED, "abort", k0)
        except Exception as exc:  # a plan bug must not take the task down
            self._abort(f"internal error in plan: {exc}", Seq.FAULT, "fault", k0)
        if self.engine.finished:
            self.engine.finished = False
            self._plan_done(self.engine.result, k0)
        peak = self.engine.synthesise(k0, out)
        for seg in self.engine.begun:
            self.phase = seg.label
            self.progress = seg.progress if seg.progress is not None else self.progress
            if seg.state is not None and is_active(self.seq) and self.pending is None:
                self._seq_to(seg.state, k0)
        self.engine.begun.clear()
        if self.info is not None and peak > self.info.limits.peak_force_n:
            np.clip(out, -self.info.limits.peak_force_n, self.info.limits.peak_force_n, out)
            self._abort(f"force saturation: {peak:.4g} N > peak force "
                        f"{self.info.limits.peak_force_n:g} N", Seq.ABORTED, "abort", k0)
        if self.io != Io.OP or self.runtime != Runtime.RUN:
            out[:] = 0.0
        self.k_next = k0 + out.shape[0]
        if self.pending is not None and self.engine.idle(self.k_next):
            self._finish_run(self.k_next)

    def _watchdog_ticks(self) -> int:
        # watchdog_s, or the credit window when that is longer (fast pacing with large
        # blocks, where W blocks are in flight by design): the sum of the two let a
        # realtime run (W * B = 4 ms) go 104 ms without feedback.
        return max(self.settings.credit_window_blocks * self.block_ticks,
                   round(self.settings.watchdog_s * self.fs))

    def _feedback_stale(self, k0: int) -> bool:
        return k0 - (self.fb_end if self.fb_end is not None else k0) >= self._watchdog_ticks()

    def _feedback_fresh(self) -> bool:
        """The latest feedback is recent enough to go OP on: within a quarter of the
        watchdog (or the credit window). A realtime chain that is still working off a
        backlog (a DAQ that came up after the task started: its early blocks arrive 100 ms
        late) must not be declared OP, or the motion it lets start trips the watchdog at
        the first hiccup; fast pacing is always within its credit window."""
        fresh = max(self.settings.credit_window_blocks * self.block_ticks,
                    self._watchdog_ticks() // 4)
        return self.fb_end is not None and self.k_next - self.fb_end <= fresh

    def _feedback_fit_for_motion(self) -> bool:
        """A motion started now would get its first feedback before the watchdog trips:
        the task runs up to W blocks ahead of its feedback by design, so the latest
        feedback may lag by at most the watchdog less W blocks. (Fast pacing, B = 50,
        W = 8: 20 ms. Feedback lost while the task stood idle had left a 40 ms lag, and the
        next motion aborted 60 ms in: found by the chaos suite after a link cut.)"""
        if self.fb_end is None:
            return False
        slack = self._watchdog_ticks() - self.settings.credit_window_blocks * self.block_ticks
        return self.k_next - self.fb_end <= slack

    def rest_check(self, k: int, hold: str = "") -> None:
        """At rest with the outputs enabled and nothing in flight (the fast or step task
        holding, its feedback collected), the outputs wait (SAFEOP, then OP on the next
        valid blocks once nothing holds them) when the shell holds them (`hold`: why, e.g.
        a peer lost or just back, its links maybe not settled) or when the feedback is too
        old for a motion to start on, instead of the next motion tripping a watchdog. (A
        running task's lag includes the blocks in flight: the watchdog's own check covers
        it.)"""
        self.io_hold = hold
        if self.io != Io.OP or is_active(self.seq) or self.pending is not None \
                or not self.engine.idle(k):
            return
        if hold:
            self._io_to(Io.SAFEOP, k, f"at rest: {hold}")
        elif not self._feedback_fit_for_motion():
            lag = k - (self.fb_end if self.fb_end is not None else k)
            self._io_to(Io.SAFEOP, k, f"at rest: latest feedback {1000 * lag / self.fs:.0f} "
                        "ms old, waiting for fresh feedback")

    def _watchdog(self, k0: int) -> None:
        if not self._feedback_stale(k0):
            return
        lag = k0 - (self.fb_end if self.fb_end is not None else k0)
        if is_active(self.seq) and self.pending is None:
            self._abort(f"feedback watchdog: no accel6 for {1000 * lag / self.fs:.0f} ms",
                        Seq.ABORTED, "abort", k0)
        if self.io == Io.OP and self.engine.idle(k0):
            self._io_to(Io.SAFEOP, k0, "feedback lost")

    # --- feedback ------------------------------------------------------------------------
    def feedback(self, k0: int, accel: np.ndarray, valid: bool) -> None:
        """accel (B, 6) SI for ticks [k0, k0 + B), W blocks after their drive."""
        self.counters["blocks_in"] += 1
        finite = K.block_peaks(accel, self._peaks)
        if not valid or not finite:
            self.counters["feedback_invalid"] += 1
            if is_active(self.seq):
                self._abort("measurement invalid", Seq.ABORTED, "abort", k0)
            self._complete(self.engine.missing(k0, accel.shape[0]), k0)
            if self.io == Io.OP and self.engine.idle(self.k_next):
                self._io_to(Io.SAFEOP, k0, "measurement invalid")
            return
        self.fb_end = k0 + accel.shape[0]
        if self.io == Io.SAFEOP and self.seq != Seq.FAULT and self.runtime == Runtime.RUN \
                and not self.io_hold and self._feedback_fresh():
            self._io_to(Io.OP, k0, "valid feedback")
        run = self.run
        if is_active(self.seq) and self.pending is None and run and k0 >= run.k_start:
            over = np.flatnonzero(self._peaks > self.peak_limit)
            if over.size:
                a = int(over[0])
                unit, scale = ("mg", 1 / 9.80665e-3) if a < 3 else ("mrad/s^2", 1e3)
                self._abort(f"peak acceleration {AXES[a]} {self._peaks[a] * scale:.4g} {unit}"
                            f" > limit {self.peak_limit[a] * scale:.4g} {unit}",
                            Seq.ABORTED, "abort", k0)
        self._complete(self.engine.feed(k0, accel), k0)

    def feedback_missing(self, k0: int) -> None:
        """The shell saw that feedback block k0 never came."""
        self.counters["feedback_missing"] += 1
        self._complete(self.engine.missing(k0, self.block_ticks), k0)

    def _complete(self, windows: list[Measurement], k: int) -> None:
        self.counters["windows"] += len(windows)
        run = self.run
        if run is None or run.kind != "test" or self.pending is not None:
            return
        # Judged against the bands in the next blocks, one window each: the fit above and
        # the judgement of a 32-line window together would overrun a 1 ms block.
        self._to_judge.extend((run, w) for w in windows if w.tag == "monitor" and w.n)

    def _judge_one(self, k: int) -> None:
        """One completed monitor window against the alarm and abort bands."""
        if not self._to_judge:
            return
        run, w = self._to_judge.popleft()
        if run is not self.run or self.pending is not None:
            self._to_judge.clear()  # that run has ended, or is ending
            return
        # the model's part too: a short window's fit that many nuisances made degenerate
        # read an off-axis 37 times its truth (a false abort on the light rig)
        u = total_uncertainty(np.hypot(w.u_noise, w.u_model), w.phasors, self.cal_budget)
        worst, text = run_verdict(run, w.phasors, u, self.settings)
        if worst == "abort":
            self._abort(f"abort band: {text}", Seq.ABORTED, "abort", k)
            self._to_judge.clear()
        elif worst == "alarm" and text not in run.alarmed:
            run.alarmed.add(text)
            self.counters["alarms"] += 1
            self._event(k, "alarm", f"alarm band: {text}", "warning")

    def fault(self, cause: str, k: int) -> None:
        """A shell-detected fault (plant or DAQ lost, ...): ramp down, FAULT latched."""
        self.counters["faults"] += 1
        self._abort(cause, Seq.FAULT, "fault", k)

    # --- ends of runs --------------------------------------------------------------------
    def _abort(self, cause: str, end: Seq, exit_status: str, k: int, ramp_s: float | None
               = None) -> None:
        """Ramp down from the next tick and end the run in `end` (ABORTED or FAULT)."""
        if self.pending is not None and _SEVERITY[end] <= _SEVERITY[self.pending[0]]:
            return  # already ramping down to an end at least this severe
        ramp = round((self.settings.abort_ramp_s if ramp_s is None else ramp_s) * self.fs)
        if end == Seq.ABORTED:
            self.counters["aborts"] += 1
        self._event(k, "abort" if end == Seq.ABORTED else "fault", cause, "error",
                    cause=cause)
        self.fault_cause = cause
        if not self.engine.idle(self.k_next) or is_active(self.seq):
            self.engine.cancel(self.k_next, ramp)
            self.phase = "abort ramp down"
            if is_active(self.seq):
                self._seq_to(Seq.RAMP_DOWN, k, cause)
            self.pending = (end, exit_status, cause)
        elif end == Seq.FAULT:
            self._seq_to(Seq.FAULT, k, cause)

    def _plan_done(self, result: object, k: int) -> None:
        run = self.run
        if run is None:
            return
        if run.kind == "identification" and isinstance(result, Frf):
            disp = float(result.info.get("max_leg_disp_m", np.nan))
            lim = self.settings.ident_stroke_check_fraction * self.info.limits.stroke_m \
                if self.info is not None else np.inf
            if disp > lim:
                # steady state beyond this leaves the transients no room before the end
                # stops, whose contact makes the response non-linear: not the rig's FRF
                self._abort(f"identification excitation moved a leg {1e3 * disp:.3g} mm "
                            f"(limit {1e3 * lim:.3g} mm, "
                            f"{self.settings.ident_stroke_check_fraction:g} of the stroke): "
                            "end-stop contact would corrupt the FRF; lower identification.level",
                            Seq.ABORTED, "abort", k)
                return
            self.frf = dataclasses.replace(result, plant_id=self.plant_id)
            self.frf_invalidated = ""
            self._warm_sweep_table()
            self._emit(self.frf.to_msg(run.uid))
            self._event(k, "frf", f"FRF identified ({result.method}, {len(result.freqs_hz)} "
                        f"lines, {result.emulated_s:.2f} s emulated, max cond "
                        f"{float(np.max(result.cond)):.3g})")
        self.pending = (Seq.DONE, "success", "")

    def _finish_run(self, k: int) -> None:
        assert self.pending is not None  # a run finishes once its end is pending
        end, exit_status, reason = self.pending
        self.pending = None
        run, self.run = self.run, None
        if run is not None:
            self._emit(stop_doc(run, k, exit_status, reason, self.fs))
        if end == Seq.DONE:
            if run is not None and run.kind in ("identification", "jog"):
                self._seq_to(self._idle_state(), k, f"{run.kind} complete"
                             + self._not_ready_because(run.kind, k))
            else:
                self._seq_to(Seq.DONE, k, "test complete")
        else:
            self._seq_to(end, k, reason)
        self.phase, self.progress = end.value.lower(), 1.0

    def _begin_run(self, kind: str, name: str, freqs: np.ndarray, k: int,
                   metadata: dict[str, object]) -> Run:
        self._run_counter += 1
        self.counters["runs"] += 1
        run = Run(self._uid_source(name, self._run_counter, k), kind, name, self.k_next, freqs,
                  self.spec)
        if kind == "test" and self.spec is not None:
            run.targets = self.spec.targets_si()
        self.run = run
        self.fault_cause = ""
        if self.fb_end is None:
            self.fb_end = self.k_next
        meta = {"block_ticks": self.block_ticks, "tick_rate_hz": self.fs, **metadata}
        if self.info is not None:
            meta.update(rig=self.info.rig, plant_kind=self.info.kind, seed=self.info.seed)
        self._emit(start_doc(run, meta))
        return run

    def _report(self, iteration: int, measured: np.ndarray, uncertainty: np.ndarray,
                final: bool, span: tuple[int, int]) -> None:
        run = self.run
        if run is None:
            return
        window_s = (span[1] - span[0]) / self.fs
        ev = evaluate_run(run, measured, uncertainty, self.settings, span, self.fs,
                          self.settings.test_taper)
        run.iterations = iteration
        estimator = (f"joint least squares (lines, DC, drift), {self.settings.test_taper} window "
                     f"{window_s:g} s")
        self._emit(results_msg(run, ev, self.k_next, iteration, final, self.frf, self.fs,
                               estimator))

    # --- status --------------------------------------------------------------------------
    def snapshot(self) -> PlcSnapshot:
        return PlcSnapshot(runtime_state=self.runtime, io_state=self.io,
                           sequencer_state=self.seq,
                           test_name=self.spec.name if self.spec is not None else "",
                           phase=self.phase, progress=float(self.progress),
                           fault_cause=self.fault_cause, counters=dict(self.counters))

    def take_outbox(self) -> list[object]:
        out, self.outbox = self.outbox, []
        return out

    def take_basis_requests(self) -> list[tuple[np.ndarray, int, str]]:
        """Fit bases the scheduled windows will need (freqs Hz, ticks, taper): the shell
        computes them ahead, off the task's blocks (a 32-line basis takes ~50 ms)."""
        out, self.engine.basis_requests = self.engine.basis_requests, []
        return out
