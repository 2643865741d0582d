"""The PLC's side of a sweep (called from commands.py): checks before motion, Start.

Before motion (LoadTest, CheckTest, Identify, Start): the band, the notching limit, and
the drive F(f) = H^-1(f) A(f) over the band (proto.sweepspec.check_sweep_drive) from the
identified FRF when it covers the band, else from the rig's model, with the force margin
of the line tests. Start builds the inverse-FRF table over the sweep's band from the
identified FRF (interpolated between its lines), the sweep source and its plan.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from microvib.controller.core.premotion import rig_model, rig_modes
from microvib.controller.core.run_records import Run
from microvib.controller.core.states import Seq
from microvib.controller.core.sweep import ESTIMATE_TICKS, Sweep, SweepConfig
from microvib.controller.core.sweep_limits import ResponseChannel
from microvib.controller.core.sweep_math import inverse_table, table_on_grid
from microvib.controller.core.sweep_points import Point
from microvib.controller.core.sweep_profile import (
    ModeZones,
    SweepHooks,
    line_results,
    pass_status,
    summarize,
    sweep_plan,
)
from microvib.proto.messages import ChannelInfo, ResultsMsg, SweepProfile
from microvib.proto.sweepspec import (
    ResponseLimit,
    SweepSpec,
    check_sweep_drive,
    check_sweep_for_rig,
    interpolate,
    response_gains,
)
from microvib.proto.testspec import MG_M_S2, MRAD, SpecIssue

if TYPE_CHECKING:
    from microvib.controller.core.commands import CommandsMixin

MAX_SETTLE_UPDATES = 12  # a slow loop (small compression) is not waited for beyond this
CHUNK_S = 0.1  # the plan looks at the sweep's alarms, aborts and passes this often


def sweep_issues(plc: CommandsMixin, spec: SweepSpec) -> tuple[list[SpecIssue], dict[str, Any]]:
    """Every problem of `spec` on the present plant, and the drive prediction."""
    info = plc.info
    if info is None:
        return [], {}
    issues = check_sweep_for_rig(spec, info.band_hz, info.limits, info.channels)
    if any(i.field in ("start_hz", "end_hz") for i in issues):
        return issues, {}
    grid = spec.grid_hz()
    model = rig_model(info, plc.jacobian)
    frf = plc.frf
    cond_max = plc.settings.reg_cond_max
    if frf is not None and not frf.covers(spec.freqs_hz()):
        h_inv = table_on_grid(*frf.scaled_inverse(cond_max), grid)
        source = f"identified FRF ({frf.method})"
    elif model is not None:
        h_inv, source = inverse_table(grid, model.frf(grid), grid, cond_max), "model FRF"
    else:
        return issues, {}
    more, pred = check_sweep_drive(spec, grid, h_inv, plc.jacobian, info.limits,
                                   plc.settings.force_margin, source, info.channels)
    return issues + more, pred


def sweep_peak_limits(spec: SweepSpec, radius_m: float, factor: float, floor_mg: float,
                      floor_mrad_s2: float) -> np.ndarray:
    """Instantaneous peak-acceleration aborts (6,) SI: the spec's, else factor times the
    largest reference of the kind over the band (the other kind through radius_m) plus
    the floor."""
    ref = np.abs(spec.reference_si(spec.grid_hz())).max(axis=0)
    s_t = max(ref[:3].max(), ref[3:].max() * radius_m)
    s_r = max(ref[3:].max(), ref[:3].max() / radius_m)
    t = spec.peak_abort_mg * MG_M_S2 if spec.peak_abort_mg is not None else \
        factor * s_t + floor_mg * MG_M_S2
    r = spec.peak_abort_mrad_s2 * MRAD if spec.peak_abort_mrad_s2 is not None else \
        factor * s_r + floor_mrad_s2 * MRAD
    return np.array([t] * 3 + [r] * 3)


def converge_ticks(spec: SweepSpec, f_hz: float, fs: int, delay_ticks: int) -> int:
    """Ticks for the loop to remove 99 % of a start error at f_hz: each update waits for
    a window and a half driven with the last correction and for the feedback's delay,
    and removes `compression` of the error."""
    win = max(spec.tracking_cycles / f_hz, spec.tracking_min_s) * fs
    kappa = spec.compression
    n = 2 if kappa >= 1.0 else min(MAX_SETTLE_UPDATES, math.ceil(math.log(0.01)
                                                                 / math.log(1.0 - kappa)))
    return round(n * (1.5 * win + delay_ticks))


def sweep_config(plc: CommandsMixin, spec: SweepSpec, settle_ticks: int) -> SweepConfig:
    """The sweep source's configuration from the spec, the FRF and the plant."""
    assert plc.frf is not None and plc.info is not None
    fs, s = plc.fs, plc.settings
    grid = spec.grid_hz(4 * 48)  # the drive's table: 0.4 % steps
    lim = plc.info.limits
    return SweepConfig(
        fs=fs, passes=spec.passes(), pass_ticks=round(spec.pass_s() * fs),
        log=spec.spacing == "log", ramp_ticks=round(spec.ramp_s * fs),
        settle_ticks=settle_ticks, grid_hz=grid,
        h_inv=table_on_grid(*plc.frf.scaled_inverse(s.reg_cond_max), grid),
        reference=spec.reference_si, force_limit=_limit_of(spec), jacobian=plc.jacobian,
        stroke_m=lim.stroke_m, speed_m_s=lim.max_speed_m_s, axes=spec.axis_index(),
        compression=spec.compression,
        noise_k=s.iteration_noise_k, tracking_cycles=spec.tracking_cycles,
        tracking_min_ticks=round(spec.tracking_min_s * fs),
        tracking_max_ticks=round(max(s.max_window_s, spec.tracking_min_s) * fs),
        alarm_db=spec.alarm_db, abort_db=spec.abort_db,
        cross_alarm_db=spec.cross_axis_alarm_db, scale_radius_m=s.offaxis_ref_radius_m,
        # a window at the end frequency, and room for one estimate to fall wholly in it
        tail_ticks=round(max(spec.tracking_cycles / spec.passes()[-1][1],
                             spec.tracking_min_s) * fs) + 2 * ESTIMATE_TICKS,
        response=_response_of(spec, plc.info.channels), refine=spec.refine_frf)


def _response_of(spec: SweepSpec, channels: list[ChannelInfo]) -> list[ResponseChannel]:
    """The spec's response limits as the sweep's channels (limits SI)."""
    def limit(r: ResponseLimit) -> Callable[[np.ndarray], np.ndarray]:
        return lambda f: interpolate(r.limit, f) * r.unit_si()

    return [ResponseChannel(r.channel, g, limit(r), r.unit_name())
            for r, g in response_gains(spec, channels)]


def _limit_of(spec: SweepSpec) -> Callable[[np.ndarray], np.ndarray] | None:
    """The notching limit as a function of frequency (N), None without notching."""
    notching = spec.notching
    if notching is None or not notching.leg_force_n:
        return None
    return lambda f: interpolate(notching.leg_force_n, f)


def profile_msg(run: Run, spec: SweepSpec, cfg: SweepConfig, index: int,
                points: list[Point], final: bool, k: int, fs: int,
                ident: dict[str, object], live: bool = False) -> ResultsMsg:
    """One pass's profile (or, live, its new points) as a ResultsMsg (sweep_profile's
    module text)."""
    f0, f1 = cfg.passes[index]
    return ResultsMsg(
        run_uid=run.uid, test_name=run.name, k=k, iteration=index,
        lines=line_results(points, cfg.axes, cfg.alarm_db, cfg.abort_db, fs),
        sweep=profile_extra(spec, points, live),
        identification=ident, emulated_s=(k - run.k_start) / fs, final=final,
        status=pass_status(points, cfg.axes, cfg.alarm_db, cfg.abort_db) if points
        else "abort",
        estimator=("sweep live: " if live else "") + (
                   f"sweep tracking filter: least squares (cos, sin, DC) at the drive's "
                   f"phase, window max({spec.tracking_cycles:g} cycles, "
                   f"{spec.tracking_min_s:g} s); pass {index + 1}/{len(cfg.passes)} "
                   f"{f0:g}->{f1:g} Hz"))


def profile_extra(spec: SweepSpec, points: list[Point], live: bool) -> SweepProfile:
    """The points' reference, notch, leg forces and limit channels (proto.messages)."""
    n, nl = len(points), len(spec.notching.limit_names()) if spec.notching else 0
    f = np.array([p.f_hz for p in points], float)
    return SweepProfile.of(
        reference=np.abs(spec.reference_si(f)) if n else np.zeros((0, 6)),
        notch=np.array([p.notch for p in points], float),
        leg_force_n=np.array([p.force_n for p in points], float).reshape(n, 6),
        limit_names=spec.notching.limit_names() if spec.notching else [],
        limit_units=spec.notching.limit_units() if spec.notching else [],
        limit_value=np.array([p.limit_value for p in points], float).reshape(n, nl),
        limit=np.array([p.limit for p in points], float).reshape(n, nl), live=live)


def start_sweep(plc: CommandsMixin, spec: SweepSpec, k: int) -> dict[str, Any]:
    """Start (the FRF covers the band and the checks passed): the sweep's plan."""
    assert plc.frf is not None
    first = spec.passes()[0][0]
    settle = max(plc._settle_ticks_for(spec.settle_s, np.array([first]), k),
                 converge_ticks(spec, first, plc.fs, plc.block_ticks
                                * plc.settings.credit_window_blocks))
    cfg = sweep_config(plc, spec, settle)
    sw = Sweep(cfg)
    modes_f, zetas = rig_modes(plc.info, rig_model(plc.info, plc.jacobian),
                               plc.settings.mode_zeta_default)
    zones = ModeZones(np.asarray(modes_f, float), np.asarray(zetas, float))
    frf = plc.frf
    ident: dict[str, object] = {"method": frf.method, "emulated_s": float(frf.emulated_s),
                                "n_lines": len(frf.freqs_hz),
                                "max_cond": float(np.max(frf.cond))}

    def profile(index: int, points: list[Point], final: bool) -> None:
        run = plc.run
        if run is None:
            return
        plc._emit(profile_msg(run, spec, cfg, index, points, final, plc.k_next, plc.fs, ident))
        f0, f1 = cfg.passes[index]
        summary: dict[str, Any] = {"pass": index, "from_hz": f0, "to_hz": f1,
                                   "final": final}
        if points:
            summary["status"] = pass_status(points, cfg.axes, cfg.alarm_db, cfg.abort_db)
            summary.update(summarize(points, cfg.axes, zones, sw.limits.names))
        if sw.refiner is not None:  # how much the online refinement did so far
            summary["refine"] = {"updates": sw.refiner.updates,
                                 "rejected": sw.refiner.rejected}
        plc._event(plc.k_next, "sweep_pass", f"sweep pass {index + 1}/{len(cfg.passes)} "
                      f"{f0:g}->{f1:g} Hz: {len(points)} profile points", "info",
                      **summary)

    def event(kind: str, text: str, severity: str, data: dict[str, object]) -> None:
        if kind == "alarm":
            plc.counters["alarms"] += 1
        plc._event(plc.k_next, kind, text, severity, **data)  # type: ignore[arg-type]

    def live(index: int, points: list[Point]) -> None:
        if plc.run is not None:
            plc._emit(profile_msg(plc.run, spec, cfg, index, points, False, plc.k_next,
                                  plc.fs, ident, live=True))

    hooks = SweepHooks(profile, event, live)
    plc.engine.start(sweep_plan(sw, hooks, round(CHUNK_S * plc.fs)), plc.k_next)
    plc.peak_limit = sweep_peak_limits(spec, plc.settings.offaxis_ref_radius_m,
                                       plc.settings.peak_abort_factor,
                                       plc.settings.peak_abort_floor_mg,
                                       plc.settings.peak_abort_floor_mrad_s2)
    run = plc._begin_run("test", spec.name, spec.freqs_hz(), k, {
        "mode": "sweep", "frf_method": frf.method, "passes": [list(p) for p in cfg.passes],
        "pass_s": cfg.pass_ticks / plc.fs, "settle_s": settle / plc.fs,
        "compression": spec.compression, "mode_zones_hz": zones.zones()})
    plc._seq_to(Seq.RAMP_UP, k, f"sweep {spec.name}")
    return {"run_uid": run.uid, "passes": len(cfg.passes),
            "duration_s": cfg.total_ticks / plc.fs, "frf_fill": []}
