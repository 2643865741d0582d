"""The PLC's command handlers (mixed into Plc): validate, act, answer; never raise.

Every refusal is a CmdReply with ok=False, `error` saying why and `field` naming the
offending field (dotted path into the command, e.g. "spec.lines.2.freq_hz").
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from microvib.controller.core.drive import forces_for, regularised_inverse
from microvib.controller.core.frf import frf_from_msg
from microvib.controller.core.ident import (
    IdentConfig,
    band_grid,
    mode_lines,
    multisine_lines,
    multisine_plan,
    on_grid,
    stepped_plan,
)
from microvib.controller.core.jog import jog_plan
from microvib.controller.core.kernels import window_ticks
from microvib.controller.core.laws import Eq15
from microvib.controller.core.line_test import RunConfig, line_test_plan, result_window_ticks
from microvib.controller.core.premotion import (
    drive_prediction,
    ident_prediction,
    rig_model,
    rig_modes,
)
from microvib.controller.core.run_records import peak_limits
from microvib.controller.core.states import Io, Runtime, Seq, is_active
from microvib.controller.core.sweep_cmd import start_sweep, sweep_issues
from microvib.proto import estimation as est
from microvib.proto.messages import (
    Abort,
    CheckTest,
    CmdReply,
    EStop,
    FrfMsg,
    GetFrf,
    GetLog,
    GetStatus,
    Identify,
    Jog,
    LoadFrf,
    LoadTest,
    Note,
    Reset,
    Start,
    Stop,
)
from microvib.proto.sweepspec import AnySpec, SweepSpec, parse_any
from microvib.proto.testspec import (
    IdentSpec,
    SpecError,
    SpecIssue,
    TestSpec,
    check_drive_limits,
    check_for_rig,
    issues_data,
    issues_text,
)

if TYPE_CHECKING:
    from microvib.controller.core.engine import Engine
    from microvib.controller.core.frf import Frf
    from microvib.controller.core.plc import PlcSnapshot
    from microvib.controller.core.run_records import Run
    from microvib.controller.core.settings import PlcSettings
    from microvib.proto.estimation import CalibrationBudget
    from microvib.proto.messages import PlantInfo, Severity


Data = dict[str, Any]  # a reply's data (JSON-like)


class Refused(Exception):
    """A refusal: why, the field to blame, and data for the reply (e.g. every violation)."""

    def __init__(self, error: str, field: str = "", data: Data | None = None) -> None:
        super().__init__(error)
        self.error, self.field, self.data = error, field, data or {}


@dataclasses.dataclass
class Prepared:
    """A command's expensive read-only part (the predictions of a Load, a Check, an
    Identify or a Start; an identification's plan), computed by `CommandsMixin.prepare`
    away from the realtime task from `inputs`. The command uses it only while those are
    still the PLC's own (compared by identity), else computes it again itself."""

    inputs: tuple[object, ...]
    spec: AnySpec | None = None
    issues: tuple[list[SpecIssue], Data] | None = None
    ident: tuple[list[SpecIssue], Data] | None = None
    frf_fill: list[Data] | None = None
    plan: tuple[IdentConfig, Any] | None = None


NOTHING_PREPARED = Prepared(())


class PlcState:
    """What the command handlers use of the PLC: its state, declared for the type checker.

    Plc (plc.py) assigns every attribute in its __init__ and defines the helpers; nothing
    here exists at run time (annotations without values, stubs under TYPE_CHECKING)."""

    settings: PlcSettings
    fs: int
    block_ticks: int
    runtime: Runtime
    io: Io
    seq: Seq
    engine: Engine
    info: PlantInfo | None
    jacobian: np.ndarray
    cal_budget: CalibrationBudget | None
    spec: AnySpec | None
    frf: Frf | None
    plant_id: str
    frf_invalidated: str
    run: Run | None
    counters: dict[str, int]
    k_next: int
    fb_end: int | None
    event_log: deque[dict[str, object]]
    event_seq: int
    fault_cause: str
    pending: tuple[Seq, str, str] | None
    peak_limit: np.ndarray

    if TYPE_CHECKING:
        def _event(self, k: int, kind: str, message: str, severity: Severity = "info",
                   source: str = "controller", **data: object) -> None: ...

        def _seq_to(self, target: Seq, k: int, reason: str = "") -> None: ...

        def _emit(self, msg: object) -> None: ...

        def _io_to(self, target: Io, k: int, reason: str = "") -> None: ...

        def _feedback_stale(self, k0: int) -> bool: ...

        def _idle_state(self) -> Seq: ...

        def _abort(self, cause: str, end: Seq, exit_status: str, k: int,
                   ramp_s: float | None = None) -> None: ...

        def _begin_run(self, kind: str, name: str, freqs: np.ndarray, k: int,
                       metadata: dict[str, object]) -> Run: ...

        def _report(self, iteration: int, measured: np.ndarray, uncertainty: np.ndarray,
                    final: bool, span: tuple[int, int]) -> None: ...

        def snapshot(self) -> PlcSnapshot: ...


class CommandsMixin(PlcState):
    """The handlers of controller/cmd, mixed into Plc."""

    def command(self, cmd: object, k: int, prepared: Prepared | None = None) -> CmdReply:
        """Handle one command from controller/cmd (with what `prepare` computed for it, if
        anything); the reply, never an exception."""
        self.counters["commands"] += 1
        try:
            data = self._dispatch(cmd, k, self._still_valid(prepared)) or {}
            return CmdReply(ok=True, state=self.seq.value, data=data)
        except Refused as exc:
            self.counters["refused"] += 1
            return CmdReply(ok=False, state=self.seq.value,
                            error=exc.error, field=exc.field, data=exc.data)
        except Exception as exc:  # a bug answered, not raised into the shell
            self.counters["refused"] += 1
            return CmdReply(ok=False, state=self.seq.value,
                            error=f"internal error: {type(exc).__name__}: {exc}")

    def prepare(self, cmd: object) -> Prepared | None:
        """The expensive read-only part of cmd (tens of ms: a multisine's predicted peaks
        over the band), from a thread other than the realtime task's, which goes on
        meanwhile; None when cmd has none, or it failed (the command then computes it, and
        refuses as it would have). Safe beside the task's own changes: the inputs are
        taken first, and a command ignores the result once any of them was replaced."""
        inputs = self._inputs()
        try:
            match cmd:
                case LoadTest(spec_json=text) | CheckTest(spec_json=text):
                    spec = parse_any(text)
                    return Prepared(inputs, spec, self._issues(spec), self._load_ident(spec),
                                    self._frf_fill(spec.freqs_hz()))
                case Identify(method=method):
                    cfg = self._ident_config(method)
                    return Prepared(inputs, issues=self._loaded_issues(),
                                    ident=self._ident_issues(cfg, method),
                                    plan=(cfg, _plan(cfg, method)))
                case Start() if self.spec is not None:
                    return Prepared(inputs, issues=self._issues(self.spec))
        except Exception:  # the command itself says what is wrong
            return None
        return None

    def _inputs(self) -> tuple[object, ...]:
        """What a command's predictions are computed from."""
        return (self.info, self.jacobian, self.frf, self.settings, self.spec)

    def _still_valid(self, prepared: Prepared | None) -> Prepared:
        """prepared while its inputs are the PLC's own, else nothing prepared."""
        if prepared is None or not all(a is b for a, b in zip(prepared.inputs, self._inputs(),
                                                               strict=True)):
            return NOTHING_PREPARED
        return prepared

    def _dispatch(self, cmd: object, k: int, ready: Prepared) -> Data | None:
        match cmd:
            case LoadTest(spec_json=text):
                return self._cmd_load(text, k, True, ready)
            case CheckTest(spec_json=text):
                return self._cmd_load(text, k, False, ready)
            case Identify(method=method):
                return self._cmd_identify(method, k, ready)
            case LoadFrf(frf=msg):
                return self._cmd_load_frf(msg, k)
            case Start(iterations=n):
                return self._cmd_start(n, k, ready)
            case Stop():
                return self._cmd_stop(k)
            case Abort(reason=reason):
                if not is_active(self.seq):
                    raise Refused(f"nothing to abort (sequencer {self.seq.value})")
                self._abort(reason or "operator abort", Seq.ABORTED, "abort", k)
                return None
            case EStop():
                self._abort("emergency stop", Seq.FAULT, "fault", k, self.settings.estop_ramp_s)
                return None
            case Reset():
                self._cmd_reset(k)
                return None
            case Jog():
                return self._cmd_jog(cmd, k)
            case GetStatus():
                return {**self.snapshot().as_data(), "spec_json": self.spec_json}
            case GetLog(since=since):
                return {"events": [e for e in self.event_log
                                   if isinstance(e["seq"], int) and e["seq"] > since],
                        "last_seq": self.event_seq}
            case Note(kind=kind, message=message):
                self._event(k, kind, message, source="operator")
                return None
            case GetFrf():
                if self.frf is None:
                    why = f": {self.frf_invalidated}" if self.frf_invalidated else " yet"
                    raise Refused(f"no FRF{why}: Identify or LoadFrf first")
                return {"frf": self.frf.to_msg(self.run.uid if self.run else "")}
            case _:
                raise Refused(f"{type(cmd).__name__} is handled by the shell, not the core",
                              "cmd")

    # --- tests ---------------------------------------------------------------------------
    def _issues(self, spec: AnySpec) -> tuple[list[SpecIssue], Data]:
        """Band and budget problems, and every limit the drive is predicted to break: from
        the identified FRF when it covers the lines, else from the rig's model (before
        anything moves), else (no model) not yet. pred: premotion.drive_prediction's."""
        issues: list[SpecIssue] = []
        pred: Data = {}
        if self.info is None:
            return issues, pred
        if isinstance(spec, SweepSpec):
            return sweep_issues(self, spec)
        issues += check_for_rig(spec, self.info.band_hz, self.settings.max_test_lines)
        freqs = spec.freqs_hz()
        model = rig_model(self.info, self.jacobian)
        if self.frf is not None and not self.frf.covers(freqs):
            h, source = self.frf.at(freqs), f"identified FRF ({self.frf.method})"
        elif model is not None:
            h, source = model.frf(freqs), "model FRF"
        else:
            return issues, pred
        more, pred = drive_prediction(freqs, h, spec.targets_si(), self.jacobian,
                                      self.info.limits, self.settings.force_margin,
                                      self.settings.reg_cond_max, source)
        return issues + more, pred

    def _frf_fill(self, freqs: np.ndarray) -> list[Data]:
        """How the FRF gives each test line (Frf.fill_notes as dicts); [] without an FRF."""
        if self.frf is None:
            return []
        modes, _ = rig_modes(self.info, rig_model(self.info, self.jacobian),
                             self.settings.mode_zeta_default)
        return [n.to_dict() for n in self.frf.fill_notes(freqs, modes,
                                                         self.settings.frf_fill_jump_ratio)]

    def _refuse(self, issues: list[SpecIssue], pred: Data) -> None:
        """Refuse naming every issue; the reply's data carries them ("violations", each a
        SpecIssue as a dict) and the predictions they came from ("predicted")."""
        raise Refused(issues_text(issues), f"spec.{issues[0].field}",
                      {"violations": issues_data(issues), "predicted": pred})

    def _cmd_load(self, text: str, k: int, load: bool, ready: Prepared) -> Data:
        if ready.spec is not None:
            spec = ready.spec
        else:
            try:
                spec = parse_any(text)
            except SpecError as exc:
                raise Refused(exc.message, f"spec.{exc.field}" if exc.field else "spec") \
                    from None
        issues, pred = ready.issues or self._issues(spec)
        more, ident_pred = ready.ident or self._load_ident(spec)
        issues = issues + more
        if issues:
            self._refuse(issues, {"test": pred, "identification": ident_pred})
        if load:
            if is_active(self.seq):
                raise Refused(f"sequencer {self.seq.value}: cannot load a test now")
            self.spec = spec
            self.spec_json = spec.model_dump_json()  # once: GetStatus returns it
            if self.seq in (Seq.IDLE, Seq.READY, Seq.DONE, Seq.ABORTED):
                self._seq_to(self._idle_state(), k, f"test {spec.name} loaded")
            what = (f"{len(spec.lines)} lines" if isinstance(spec, TestSpec) else
                    f"sweep {spec.start_hz:g}-{spec.end_hz:g} Hz, {len(spec.passes())} passes")
            self._event(k, "test_loaded", f"test {spec.name} loaded ({what})", name=spec.name)
        fill = ready.frf_fill if ready.frf_fill is not None else self._frf_fill(spec.freqs_hz())
        return {"name": spec.name, "lines_hz": spec.freqs_hz().tolist(), "predicted": pred,
                "predicted_identification": ident_pred, "frf_fill": fill}

    def _loaded_issues(self) -> tuple[list[SpecIssue], Data]:
        """_issues of the loaded test (nothing loaded: none)."""
        return self._issues(self.spec) if self.spec is not None else ([], {})

    def _load_ident(self, spec: AnySpec) -> tuple[list[SpecIssue], Data]:
        """What the spec's own identification (which moves the rig first) is predicted to
        break, and its prediction; nothing without a plant."""
        if self.info is None:
            return [], {}
        method = spec.identification.method
        return self._ident_issues(self._ident_config(method, spec), method)

    def _plant_info(self) -> PlantInfo:
        """The plant's description; the handlers that need it run only in runtime RUN."""
        if self.info is None:
            raise Refused(f"runtime {self.runtime.value}: no plant description yet")
        return self.info

    def _movable(self, allowed: tuple[Seq, ...]) -> None:
        if self.runtime != Runtime.RUN:
            raise Refused(f"runtime {self.runtime.value}: no plant description yet")
        if self.io != Io.OP:
            raise Refused(f"IO state {self.io.value}: outputs not enabled (needs valid "
                          "feedback)", field="io_state")
        if self.seq not in allowed:
            raise Refused(f"sequencer {self.seq.value}: allowed only in "
                          + ", ".join(s.value for s in allowed))

    def _cmd_identify(self, method: str, k: int, ready: Prepared) -> Data:
        self._movable((Seq.IDLE, Seq.READY, Seq.DONE))
        cfg, plan = ready.plan or (self._ident_config(method), None)
        # before anything moves: the excitation itself, and the loaded test's drive
        issues, spec_pred = ready.issues or self._loaded_issues()
        more, pred = ready.ident or self._ident_issues(cfg, method)
        if issues + more:
            self._refuse(issues + more, {"identification": pred, "test": spec_pred})
        self.engine.start(plan if plan is not None else _plan(cfg, method), self.k_next)
        self.peak_limit = peak_limits(None, self.settings)
        name = self.spec.name if self.spec is not None else "identify"
        run = self._begin_run("identification", name, cfg.freqs_hz, k, {
            "method": method, "window_s": (cfg.window_ticks or cfg.base_period_ticks) / self.fs
            if method == "multisine" else None})
        self._seq_to(Seq.IDENTIFYING, k, f"{method}, {len(cfg.freqs_hz)} lines")
        return {"run_uid": run.uid, "lines_hz": cfg.freqs_hz.tolist(), "method": method,
                "predicted": pred}

    def _cmd_jog(self, cmd: Jog, k: int) -> Data:
        self._movable((Seq.IDLE, Seq.READY, Seq.DONE))
        info = self._plant_info()
        limits = info.limits
        if cmd.amplitude_n > limits.peak_force_n:
            raise Refused(f"amplitude_n {cmd.amplitude_n:g} N exceeds the leg's peak force "
                          f"{limits.peak_force_n:g} N", "amplitude_n")
        lo, hi = info.band_hz
        if not 0.5 * lo <= cmd.freq_hz <= hi:
            raise Refused(f"freq_hz {cmd.freq_hz:g} outside {0.5 * lo:g}..{hi:g} Hz", "freq_hz")
        duration = round(cmd.duration_s * self.fs)
        self.engine.start(jog_plan(cmd.leg, cmd.freq_hz, cmd.amplitude_n, duration,
                                   round(self.settings.ident_ramp_s * self.fs)), self.k_next)
        self.peak_limit = peak_limits(None, self.settings)
        run = self._begin_run("jog", f"jog-leg{cmd.leg}", np.array([cmd.freq_hz]), k,
                              {"leg": cmd.leg, "amplitude_n": cmd.amplitude_n})
        self._seq_to(Seq.JOGGING, k, f"jog leg {cmd.leg} at {cmd.freq_hz:g} Hz")
        return {"run_uid": run.uid, "duration_ticks": duration}

    def _ident_issues(self, cfg: IdentConfig, method: str) -> tuple[list[SpecIssue], Data]:
        """The identification excitation's predicted limit violations and prediction
        (premotion.ident_prediction), from the rig's model, else from an FRF identified
        over these lines; nothing to predict from: ([], {})."""
        model = rig_model(self.info, self.jacobian)
        if model is not None:
            h, source = model.frf(cfg.freqs_hz), "model FRF"
        elif self.frf is not None and not self.frf.covers(cfg.freqs_hz):
            h, source = self.frf.at(cfg.freqs_hz), f"identified FRF ({self.frf.method})"
        else:
            return [], {}
        return ident_prediction(cfg, method, h, self._plant_info().limits,
                                self.settings.force_margin, source)

    def _warm_sweep_table(self) -> None:
        """A new FRF under a loaded sweep: its inverse now, while nothing moves, so that
        Start (in the realtime task, at the sweep's first block) only interpolates."""
        if isinstance(self.spec, SweepSpec) and self.frf is not None:
            self.frf.scaled_inverse(self.settings.reg_cond_max)

    def _ident_config(self, method: str, spec: AnySpec | None = None) -> IdentConfig:
        """The plan's configuration for `spec` (default: the loaded test; none: the band)."""
        spec = spec if spec is not None else self.spec
        ident = spec.identification if spec is not None else IdentSpec()
        # a sweep has no lines of its own: the band's grid covers it (sweepspec)
        lines = spec.freqs_hz() if isinstance(spec, TestSpec) else None
        s, fs, info = self.settings, self.fs, self._plant_info()
        band = (float(info.band_hz[0]), float(info.band_hz[1]))  # the plant's
        if s.multisine_band_hz is not None:  # narrowed by the operator's setting
            band = (max(s.multisine_band_hz[0], band[0]), min(s.multisine_band_hz[1], band[1]))
        if lines is not None and len(lines):  # the test's own lines, always
            band = (min(band[0], float(np.min(lines))), max(band[1], float(np.max(lines))))
        lim = info.limits
        common: Data = dict(fs=fs, peak_force_n=lim.peak_force_n, level=ident.level,
                      max_window_ticks=round(s.max_window_s * fs),
                      ramp_ticks=round(s.ident_ramp_s * fs),
                      # rest after the excitation until the in-band modes have rung down:
                      # a test would start on the ringing (a 70 mg peak abort, measured)
                      quiet_ticks=round(max(s.ident_quiet_s, s.stepped_mode_settle_tau
                                            * self._mode_tau_s(band)) * fs),
                      min_measure_ticks=round(s.stepped_min_measure_s * fs),
                      jacobian=self.jacobian, stroke_m=lim.stroke_m,
                      max_speed_m_s=lim.max_speed_m_s,
                      stroke_fraction=s.ident_stroke_fraction,
                      probe_fraction=s.ident_probe_fraction)
        if method == "stepped":
            freqs = lines if lines is not None else band_grid(band, s.multisine_lines, 1.0)
            # each step's blend rings the in-band modes: let them die away before measuring
            settle_s = max(ident.settle_s, s.stepped_mode_settle_tau * self._mode_tau_s(band))
            return IdentConfig(freqs_hz=np.sort(freqs), settle_ticks=round(settle_s * fs),
                               periods=ident.periods, blend_ticks=round(s.stepped_blend_s * fs),
                               taper=s.stepped_taper, **common)
        freqs, settle_s, modes_in_band = self._multisine_lines(band, lines)
        coarse = bool(np.all(on_grid(freqs, 1.0 / s.multisine_period_s)))
        n0 = round(s.multisine_period_s * fs)
        refine = self._lines_at_modes(band, lines)
        return IdentConfig(freqs_hz=freqs, settle_ticks=round(settle_s * fs),
                           refine_hz=refine, refine_blend_ticks=round(s.stepped_blend_s * fs),
                           refine_settle_ticks=round(max(ident.settle_s, s.stepped_mode_settle_tau
                                                         * self._mode_tau_s(band)) * fs),
                           periods=s.multisine_periods_modes if modes_in_band
                           else s.multisine_periods,
                           blend_ticks=round(s.multisine_blend_s * fs), base_period_ticks=n0,
                           window_ticks=0 if coarse else s.multisine_window_periods * n0,
                           **common)

    def _lines_at_modes(self, band: tuple[float, float], lines: np.ndarray | None
                        ) -> np.ndarray:
        """The test lines within multisine_refine_zetas half-power widths (zeta f) of an
        in-band mode: the multisine measures them again by the stepped method."""
        if lines is None or not len(lines) or self.settings.multisine_refine_zetas <= 0:
            return np.zeros(0)
        near = [f for f in lines for fm, z in self._modes_in(band)
                if abs(f - fm) <= self.settings.multisine_refine_zetas * max(z, 1e-3) * fm]
        return np.unique(np.asarray(near, float))

    def _modes_in(self, band: tuple[float, float]) -> list[tuple[float, float]]:
        """The rig's modes inside `band`: (frequency Hz, damping ratio) each."""
        modes, zetas = rig_modes(self.info, rig_model(self.info, self.jacobian),
                                 self.settings.mode_zeta_default)
        return [(f, z) for f, z in zip(modes, zetas, strict=True) if band[0] <= f <= band[1]]

    def _mode_tau_s(self, band: tuple[float, float]) -> float:
        """The longest decay time 1 / (zeta w) of the rig's modes inside `band`, s (0: none
        or the plant states none)."""
        return _decay_time_s(self._modes_in(band))

    def _test_settle_ticks(self, spec: TestSpec, k: int) -> int:
        """The spec's settle, extended (with an event saying so) to test_mode_settle_tau
        decay times of the slowest mode inside the test's span of lines: a mode still
        ringing beside a line reads as that line's error."""
        return self._settle_ticks_for(spec.settle_s, spec.freqs_hz(), k)

    def _settle_ticks_for(self, settle_spec_s: float, freqs: np.ndarray, k: int) -> int:
        """_test_settle_ticks for a settle of settle_spec_s s before freqs (Hz)."""
        tau = self._mode_tau_s((0.8 * float(np.min(freqs)), 1.2 * float(np.max(freqs))))
        settle_s = max(settle_spec_s, self.settings.test_mode_settle_tau * tau)
        if settle_s > settle_spec_s:
            self._event(k, "settle_extended", f"settle {settle_spec_s:g} s extended to "
                        f"{settle_s:.1f} s: a mode of the rig inside the test's lines rings "
                        f"for {tau:.2f} s (decay time)", settle_s=float(settle_s), tau_s=float(tau))
        return round(settle_s * self.fs)

    def _multisine_lines(self, band: tuple[float, float], lines: np.ndarray | None
                         ) -> tuple[np.ndarray, float, bool]:
        """The multisine's lines (Hz), settle (s) and whether modes lie in the band: the
        band grid, every test line, and
        lines around the in-band modes (mode_lines) on the fine grid of a window of
        multisine_window_periods base periods; an in-band mode rings at the lines beside
        it, so the settle lasts until it has died away."""
        s = self.settings
        fine_df = 1.0 / (s.multisine_window_periods * s.multisine_period_s)
        inband = self._modes_in(band) if s.multisine_refine_modes else []
        extra = mode_lines(band, np.array([f for f, _ in inband]),
                           np.array([z for _, z in inband]), fine_df)
        freqs = multisine_lines(band_grid(band, s.multisine_lines, s.multisine_period_s),
                                lines, extra, band, fine_df)
        settle_s = max(s.multisine_settle_s, s.multisine_mode_settle_tau * _decay_time_s(inband))
        return freqs, settle_s, bool(inband)

    def _cmd_load_frf(self, msg: FrfMsg, k: int) -> Data:
        if is_active(self.seq):
            raise Refused(f"sequencer {self.seq.value}: cannot replace the FRF now")
        try:
            frf = frf_from_msg(msg)
        except ValueError as exc:
            text = str(exc)
            raise Refused(text, text.split(":", 1)[0]) from None
        if frf.plant_id and frf.plant_id != self.plant_id:
            raise Refused(f"plant changed since identification: this FRF is of plant "
                          f"{frf.plant_id}, the plant now is {self.plant_id}", "frf.plant_id")
        # an FRF of no particular plant (a model) is bound to the plant present now
        self.frf = dataclasses.replace(frf, plant_id=self.plant_id)
        self.frf_invalidated = ""
        self._warm_sweep_table()
        if self.seq in (Seq.IDLE, Seq.READY, Seq.DONE):
            self._seq_to(self._idle_state(), k, "FRF loaded")
        self._event(k, "frf_loaded", f"FRF loaded ({frf.method}, {len(frf.freqs_hz)} lines)")
        return {"lines": len(frf.freqs_hz), "max_cond": float(np.max(frf.cond))}

    def _cmd_start(self, iterations: int | None, k: int, ready: Prepared) -> Data:
        spec: AnySpec | None = self.spec
        if spec is None:
            raise Refused("no test loaded", "spec")
        if self.frf is None and self.frf_invalidated:
            raise Refused(f"{self.frf_invalidated}: Identify again", "frf")
        self._movable((Seq.READY, Seq.DONE))
        freqs = spec.freqs_hz()
        if self.frf is None or self.frf.covers(freqs):
            raise Refused("the FRF does not cover the test's lines: Identify or LoadFrf")
        issues, pred = ready.issues or self._issues(spec)
        if issues:
            self._refuse(issues, {"test": pred})
        if isinstance(spec, SweepSpec):
            return start_sweep(self, spec, k)
        fill = self._frf_fill(freqs)
        inv = regularised_inverse(self.frf.at(freqs), self.settings.reg_cond_max)
        targets = spec.targets_si()
        n_iter = spec.iteration.count if iterations is None else iterations
        cfg = RunConfig(freqs, targets, forces_for(inv.h_inv, targets), inv.h_inv,
                        self._law(spec.iteration.gain), n_iter, spec.iteration.tolerance_pct,
                        self._law(self.settings.online_gain) if spec.iteration.online else None,
                        round(spec.ramp_s * self.fs), self._test_settle_ticks(spec, k),
                        round(spec.dwell_s * self.fs), self._window(freqs),
                        self.settings.offaxis_ref_radius_m, self.cal_budget, self.fs,
                        self.settings.test_taper, *_nuisances(
                            freqs, self.settings.fit_harmonics, self.fs, self._window(freqs),
                            round(spec.dwell_s * self.fs)))
        self.engine.start(line_test_plan(cfg, self._report, self._force_check(freqs, targets)),
                          self.k_next)
        self.peak_limit = peak_limits(spec, self.settings)
        run = self._begin_run("test", spec.name, freqs, k, {
            "iterations": n_iter, "frf_method": self.frf.method, "cond": inv.cond.tolist(),
            "regularised": inv.regularised.tolist(), "frf_fill": fill})
        self._seq_to(Seq.RAMP_UP, k, f"test {spec.name}")
        return {"run_uid": run.uid, "iterations": n_iter, "cond": inv.cond.tolist(),
                "frf_fill": fill}

    def _law(self, gain: float) -> Eq15:
        return Eq15(gain, self.settings.iteration_noise_k, self.settings.iteration_cond_soft)

    def _window(self, freqs: np.ndarray) -> int:
        s = self.settings
        return window_ticks(freqs, self.fs, max(s.window_min_s, s.window_min_periods
                                                / float(np.min(freqs))), s.max_window_s)

    def _force_check(self, freqs: np.ndarray, targets: np.ndarray
                     ) -> Callable[[np.ndarray], str | None]:
        def check(forces: np.ndarray) -> str | None:
            issues = check_drive_limits(freqs, forces, targets, self.jacobian,
                                        self._plant_info().limits, 1.0)
            return issues[0].message if issues else None
        return check

    def _cmd_stop(self, k: int) -> Data | None:
        if self.seq in (Seq.RAMP_UP, Seq.RUNNING):
            assert self.spec is not None  # a test runs only with its spec loaded
            self.engine.cancel(self.k_next, round(self.spec.ramp_s * self.fs))
            self._seq_to(Seq.RAMP_DOWN, k, "operator stop")
            self.pending = (Seq.DONE, "success", "operator stop")
            return None
        if self.seq == Seq.IDENTIFYING:
            self._abort("operator stop during identification", Seq.ABORTED, "abort", k)
            return None
        if self.seq == Seq.JOGGING:
            # a jog stops as it ends: ramped to rest, back to IDLE/READY, the run a success
            # stopped by the operator (found by the chaos suite: Stop was refused)
            self.engine.cancel(self.k_next, round(self.settings.ident_ramp_s * self.fs))
            self.pending = (Seq.DONE, "success", "operator stop")
            self._event(k, "jog_stopped", "jog stopped by the operator: ramping to rest")
            return None
        raise Refused(f"nothing to stop (sequencer {self.seq.value})")

    def _cmd_reset(self, k: int) -> None:
        if not self.engine.idle(self.k_next) or self.pending is not None:
            raise Refused("ramp down in progress: reset when the outputs are zero")
        if self.io == Io.OP and self._feedback_stale(self.k_next):
            # A fault (a peer lost) left the outputs enabled on feedback that stopped long
            # ago (an idle task makes no blocks, so its watchdog never looked): they wait
            # for fresh feedback again, or the next motion would abort at once on the
            # feedback watchdog ("no accel6 for 200 ms").
            self._io_to(Io.SAFEOP, k, "reset: waiting for fresh feedback")
            self.fb_end = self.k_next
        if self.seq in (Seq.FAULT, Seq.ABORTED, Seq.DONE):
            self._seq_to(self._idle_state(), k, "reset")
        self.fault_cause = ""
        return None


def _nuisances(freqs: np.ndarray, order: int, fs: int, window_ticks: int, dwell_ticks: int
               ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """A line test's nuisances (estimation.harmonics) for its monitor windows, those their
    check fit keeps (the harmonics, without the intermodulation products; None: there are
    none), and the nuisances of its result-long windows."""
    f_max_hz = 0.5 * fs
    every = est.harmonics(freqs, order, f_max_hz, window_s=window_ticks / fs)
    harm = est.harmonics(freqs, order, f_max_hz, products=False)
    result_s = result_window_ticks(dwell_ticks, window_ticks) / fs
    return (every, (harm if len(harm) < len(every) else None),
            est.harmonics(freqs, order, f_max_hz, window_s=result_s))


def _plan(cfg: IdentConfig, method: str) -> Any:
    """The identification's plan (a multisine's excitation is scaled to its peak)."""
    return stepped_plan(cfg) if method == "stepped" else multisine_plan(cfg)


def _decay_time_s(modes: list[tuple[float, float]]) -> float:
    """The longest decay time 1 / (zeta w), s, of modes (frequency Hz, damping ratio); 0
    for none."""
    return max((1.0 / (2 * np.pi * f * max(z, 1e-3)) for f, z in modes), default=0.0)
