"""PlcSettings: everything tunable in the emulated PLC core (frozen, typed, ranges named)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field


class PlcSettings(BaseModel):
    """Tunables of the PLC core. Times in emulated seconds.

    credit_window_blocks: the most drive blocks the shell keeps in flight (W); the
    feedback watchdog trips after watchdog_s without feedback, or W blocks if longer.
    abort_ramp_s / estop_ramp_s: cosine ramp to zero on abort / emergency stop.
    reg_cond_max: above this condition number (SI) the drive uses a Tikhonov-regularised
    inverse with lambda = sigma_max / reg_cond_max.
    force_margin: fraction of the instantaneous actuator limits (peak force, stroke,
    speed) a predicted drive may use (the RMS force is held to the continuous rating).
    peak_abort_factor / peak_abort_floor_*: default instantaneous peak-acceleration abort
    = factor * (largest per-axis sum of targets of the kind) + floor, when the spec sets none.
    ident_peak_abort_*: the same abort during identification.
    offaxis_ref_radius_m: converts angular to tangential acceleration (alpha * r) when an
    off-axis residual has no target of its own kind on the line.
    multisine_*: the band grid of multisine identification (lines snapped to a grid of
    1 / multisine_period_s Hz, at least multisine_lines of them).
    online_gain: gain of the online correction while running (when the spec asks for it).
    iteration_noise_k: eq. (15) corrects only the error beyond this many standard
    uncertainties of the estimate (0: the raw error). iteration_cond_soft: above this
    condition number of a line's FRF the iteration gain falls as cond_soft / cond.
    window_min_s / window_min_periods: a test's demodulation window holds at least this
    long and this many periods of its lowest line (integer periods of every line if <=
    max_window_s). ident_ramp_s: ramp in and out of identification.
    ident_stroke_fraction: identification keeps the predicted leg displacement and speed
    within this fraction of the stroke and speed limits (stepped: each line; multisine:
    the worst-case sum over its lines), measured by a probe pass at ident_probe_fraction
    of the level; the rest is transient margin.
    ident_stroke_check_fraction: an identification whose measured steady-state leg
    motion exceeded this fraction of the stroke is refused (ABORTED): its transients may
    have hit the end stops (both methods).
    fit_harmonics: a test's line fits also fit the harmonics 2..n of every line (and drop
    them): the rig's own harmonics of a large line must not pass for a nearby line
    (measured: the 2nd harmonic of a 5.612 Hz line, 11.224 Hz, amplified by the 11.7 Hz
    z mode, read as a 5 % off-axis residual at 11.152 Hz; 1 = none).
    test_taper: weighting of a test's joint line fits (monitor, iterations, result):
    "hann" keeps what the fit does not model (suspension modes ringing, intermodulation of
    large lines at their difference frequencies) from leaking into the lines, at 1.2 times
    the noise of "rect" (measured: a 1.2 Hz intermodulation product put 3e-4 rad/s^2 into
    a 15.5 Hz line over a 0.55 s rectangular window, and iteration "corrected" it).
    stepped_taper: demodulation window of stepped identification; "hann" rejects the
    suspension modes still ringing after the settle (at 5 Hz with a 2 s settle: 0.016 %
    error instead of 0.13 %), "rect" is the paper's plain integral over whole periods.
    stepped_mode_settle_tau / test_mode_settle_tau: the settle of each stepped
    identification step / of a test lasts at least this many decay times 1 / (zeta w) of
    the slowest mode in the band / inside the test's lines (light payload, 5.612 Hz next
    to the 5.5 Hz modes at 2 %: stepped 0.44 % with a 4-decay-time settle, 0.03 % with 7).
    multisine_refine_zetas: test lines within this many half-power widths (zeta f) of an
    in-band mode are measured again by the stepped method after the multisine (0: never):
    there the FRF's condition number turns the multisine's 0.1 % into a 1.5-2 % drive
    error, the stepped method, one leg at full budget, reaches 0.03 %.
    multisine_periods_modes: windows averaged per sub-block when modes lie in the band:
    the excitation there is held low by the stroke and speed limits, so noise sets the
    accuracy near the modes (light payload, 5.612 Hz beside the 5.5 Hz modes: 0.31 % with
    2 windows, 0.11 % with 6, 0.22 % with 2 and twice the settle; an error that the FRF's
    condition number of 32 makes a 4 % off-axis residual of the drive).
    multisine_window_periods: when the multisine holds lines off its 1 / period grid (test
    lines, mode lines) each window spans this many base periods (its bins are
    1 / (periods * period) apart; mode lines snap to that fine grid).
    multisine_refine_modes: add lines around the rig's modes inside the band (rule in
    ident.mode_lines); the settle then also lasts multisine_mode_settle_tau time
    constants 1 / (zeta w) of the slowest such mode, so its ring has died away.
    mode_zeta_default: the damping ratio assumed for modes the plant states without a
    model (PlantInfo.modes only).
    frf_fill_jump_ratio: a test line interpolated between two FRF lines whose spectral
    norms differ by more than this factor is flagged (as is one with a mode between).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    watchdog_s: Annotated[float, Field(gt=0.0, le=10.0)] = 0.1
    credit_window_blocks: Annotated[int, Field(ge=1, le=64)] = 8
    abort_ramp_s: Annotated[float, Field(gt=0.0, le=10.0)] = 0.1
    estop_ramp_s: Annotated[float, Field(gt=0.0, le=1.0)] = 0.01
    reg_cond_max: Annotated[float, Field(gt=1.0)] = 1.0e3
    force_margin: Annotated[float, Field(gt=0.0, le=1.0)] = 0.9
    max_test_lines: Annotated[int, Field(ge=1, le=32)] = 32
    event_log_size: Annotated[int, Field(ge=10, le=100_000)] = 1000  # GetLog ring
    peak_abort_factor: Annotated[float, Field(gt=1.0)] = 3.0
    peak_abort_floor_mg: Annotated[float, Field(gt=0.0)] = 20.0
    peak_abort_floor_mrad_s2: Annotated[float, Field(gt=0.0)] = 2000.0
    ident_peak_abort_mg: Annotated[float, Field(gt=0.0)] = 2000.0
    ident_peak_abort_mrad_s2: Annotated[float, Field(gt=0.0)] = 200_000.0
    offaxis_ref_radius_m: Annotated[float, Field(gt=0.0)] = 0.15
    stepped_blend_s: Annotated[float, Field(gt=0.0, le=10.0)] = 0.5
    stepped_min_measure_s: Annotated[float, Field(gt=0.0, le=60.0)] = 0.1
    stepped_taper: Literal["rect", "hann"] = "hann"
    test_taper: Literal["rect", "hann"] = "hann"
    fit_harmonics: Annotated[int, Field(ge=1, le=5)] = 3
    multisine_lines: Annotated[int, Field(ge=6, le=120)] = 64
    # None: identify over the plant's band_hz (PlantInfo); a pair narrows it (the test's own
    # lines are identified in any case)
    multisine_band_hz: tuple[float, float] | None = None
    multisine_period_s: Annotated[float, Field(ge=0.1, le=60.0)] = 1.0
    multisine_blend_s: Annotated[float, Field(ge=0.0, le=10.0)] = 2.0
    multisine_settle_s: Annotated[float, Field(ge=0.0, le=60.0)] = 3.0
    multisine_periods: Annotated[int, Field(ge=1, le=100)] = 2
    multisine_periods_modes: Annotated[int, Field(ge=1, le=100)] = 6
    stepped_mode_settle_tau: Annotated[float, Field(ge=0.0, le=20.0)] = 7.0
    multisine_refine_zetas: Annotated[float, Field(ge=0.0, le=50.0)] = 5.0
    test_mode_settle_tau: Annotated[float, Field(ge=0.0, le=20.0)] = 5.0
    ident_ramp_s: Annotated[float, Field(gt=0.0, le=10.0)] = 0.5
    ident_quiet_s: Annotated[float, Field(ge=0.0, le=60.0)] = 3.0
    ident_stroke_fraction: Annotated[float, Field(gt=0.0, le=1.0)] = 0.25
    ident_probe_fraction: Annotated[float, Field(gt=0.0, le=1.0)] = 0.1
    ident_stroke_check_fraction: Annotated[float, Field(gt=0.0, le=1.0)] = 0.5
    online_gain: Annotated[float, Field(gt=0.0, le=1.0)] = 0.3
    iteration_noise_k: Annotated[float, Field(ge=0.0, le=10.0)] = 2.0
    iteration_cond_soft: Annotated[float, Field(ge=1.0)] = 100.0
    max_window_s: Annotated[float, Field(gt=0.0, le=60.0)] = 2.0
    window_min_s: Annotated[float, Field(gt=0.0, le=60.0)] = 0.2
    window_min_periods: Annotated[int, Field(ge=1, le=1000)] = 5
    multisine_window_periods: Annotated[int, Field(ge=1, le=20)] = 4
    multisine_refine_modes: bool = True
    multisine_mode_settle_tau: Annotated[float, Field(ge=0.0, le=20.0)] = 7.0
    mode_zeta_default: Annotated[float, Field(gt=0.0, le=1.0)] = 0.02
    frf_fill_jump_ratio: Annotated[float, Field(gt=1.0)] = 1.5
