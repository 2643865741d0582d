"""Test specifications: what a micro-vibration test asks of the rig.

A `TestSpec` is a frozen pydantic model (extra keys refused); targets are in operator units
with the unit in the field name (`x_mg`, `rx_mrad_s2`, phases in degrees, cosine reference at
t = k / fs). `targets_si()` turns them into SI phasors for the controller.

Two layers of validation:
- static (the model itself): finite, non-negative amplitudes, positive distinct frequencies,
  at least one target per line, at most MAX_LINES lines, abort band >= alarm band;
- rig-dependent (`check_for_rig`, `check_drive_limits`): frequency inside the plant's band,
  line count against the task's budget, and the drive a FRF predicts against the actuator
  limits. Each problem is a `SpecIssue` naming the field (dotted path) and the allowed range.

TOML: a single test is a table with `name`, `[[lines]]`, ...; a preset file holds
`[defaults]` (merged into every row) and `[[rows]]`, each row one TestSpec. Bundled presets
live in `proto/presets/<name>.toml` and load with `load_tests("paper-table3")`.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from microvib.proto.messages import AXES, LegLimits

MG_M_S2 = 9.80665e-3  # 1 mg in m/s^2
MRAD = 1e-3  # 1 mrad/s^2 in rad/s^2
MAX_LINES = 32  # static upper bound; the task may allow fewer (check_for_rig)
PRESET_DIR = Path(__file__).resolve().parent / "presets"
TARGET_FIELDS = ("x_mg", "y_mg", "z_mg", "rx_mrad_s2", "ry_mrad_s2", "rz_mrad_s2")
PHASE_FIELDS = tuple(f"{a}_phase_deg" for a in AXES)
AXIS_UNIT = ("mg", "mg", "mg", "mrad/s^2", "mrad/s^2", "mrad/s^2")
AXIS_SCALE = np.array([MG_M_S2] * 3 + [MRAD] * 3)  # operator unit -> SI, per axis

Amp = Annotated[float, Field(ge=0.0, le=1e6, allow_inf_nan=False)]
Phase = Annotated[float, Field(ge=-360.0, le=360.0, allow_inf_nan=False)]


class SpecError(ValueError):
    """A spec that cannot be used; `field` is the dotted path of the culprit."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}" if field else message)
        self.field = field
        self.message = message


class SpecIssue(BaseModel):
    """One rig-dependent problem: the field to blame and what is wrong.

    A predicted limit violation also carries its figures (None / "" otherwise): the leg
    (1-6), the line index and frequency (Hz) contributing most, the quantity ("peak
    force", "RMS force", "leg stroke", "leg speed"), the predicted value and the limit in
    `unit` (N, m, m/s), and the source of the prediction (e.g. "model FRF").
    """

    model_config = ConfigDict(frozen=True)
    field: str
    message: str
    leg: int | None = None
    line: int | None = None
    freq_hz: float | None = None
    quantity: str = ""
    predicted: float | None = None
    limit: float | None = None
    unit: str = ""
    source: str = ""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class LineSpec(_Frozen):
    """One spectral line: its frequency and the peak target on each axis."""

    freq_hz: Annotated[float, Field(gt=0.0, le=5000.0, allow_inf_nan=False)]
    x_mg: Amp = 0.0
    y_mg: Amp = 0.0
    z_mg: Amp = 0.0
    rx_mrad_s2: Amp = 0.0
    ry_mrad_s2: Amp = 0.0
    rz_mrad_s2: Amp = 0.0
    x_phase_deg: Phase = 0.0
    y_phase_deg: Phase = 0.0
    z_phase_deg: Phase = 0.0
    rx_phase_deg: Phase = 0.0
    ry_phase_deg: Phase = 0.0
    rz_phase_deg: Phase = 0.0

    @model_validator(mode="after")
    def _some_target(self) -> LineSpec:
        if all(getattr(self, f) == 0.0 for f in TARGET_FIELDS):
            raise ValueError("every target is zero: set at least one of "
                             + ", ".join(TARGET_FIELDS))
        return self

    def targets_operator(self) -> np.ndarray:
        """Peak targets per axis in operator units (mg, mrad/s^2), shape (6,)."""
        return np.array([getattr(self, f) for f in TARGET_FIELDS])

    def phases_rad(self) -> np.ndarray:
        return np.radians([getattr(self, f) for f in PHASE_FIELDS])


class IdentSpec(_Frozen):
    """How the FRF is identified before the test (the Identify command may override method).

    level: peak force of each leg's excitation as a fraction of the rig's peak force.
    settle_s: time after every change of excitation before demodulation starts.
    periods: stepped: periods of each line demodulated (at least 0.1 s); multisine:
    base periods demodulated per sub-block (>= 2 gives a noise estimate).
    """

    method: Literal["stepped", "multisine"] = "stepped"
    level: Annotated[float, Field(gt=0.0, le=0.8)] = 0.25
    settle_s: Annotated[float, Field(ge=0.0, le=60.0)] = 1.0
    periods: Annotated[int, Field(ge=1, le=10_000)] = 20


class IterSpec(_Frozen):
    """Eq. (15) iterations: F_{j+1} = F_j - gain H^-1 (A_j - A). count 0 = none (the paper).

    tolerance_pct: iterations stop early once every axis is within it. online: keep
    correcting with the same law during the dwell.
    """

    count: Annotated[int, Field(ge=0, le=20)] = 0
    gain: Annotated[float, Field(gt=0.0, le=1.0)] = 1.0
    tolerance_pct: Annotated[float, Field(gt=0.0, le=100.0)] = 0.5
    online: bool = False


class TestSpec(_Frozen):
    """A line-spectrum test: lines, bands, timing, identification and iteration settings.

    alarm_pct / abort_pct: magnitude error (and off-axis residual) bands, % of target.
    ramp_s: cosine ramp up and down. settle_s: wait after the ramp (and after each
    iteration step) before estimates count. dwell_s: measured steady state.
    peak_abort_mg / peak_abort_mrad_s2: instantaneous peak acceleration aborts; None =
    derived by the controller from the targets (its settings say how).
    """

    __test__ = False  # not a pytest class

    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]
    description: str = ""
    lines: Annotated[list[LineSpec], Field(min_length=1, max_length=MAX_LINES)]
    alarm_pct: Annotated[float, Field(gt=0.0, le=100.0)] = 5.0
    abort_pct: Annotated[float, Field(gt=0.0, le=1000.0)] = 30.0
    ramp_s: Annotated[float, Field(ge=0.01, le=60.0)] = 0.5
    settle_s: Annotated[float, Field(ge=0.0, le=60.0)] = 1.0
    dwell_s: Annotated[float, Field(gt=0.0, le=3600.0)] = 2.0
    identification: IdentSpec = IdentSpec()
    iteration: IterSpec = IterSpec()
    peak_abort_mg: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = None
    peak_abort_mrad_s2: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = None

    @model_validator(mode="after")
    def _consistent(self) -> TestSpec:
        if self.abort_pct < self.alarm_pct:
            raise SpecError("abort_pct", f"must be >= alarm_pct ({self.alarm_pct})")
        seen: dict[float, int] = {}
        for i, line in enumerate(self.lines):
            key = round(line.freq_hz, 6)
            if key in seen:
                raise SpecError(f"lines.{i}.freq_hz", f"duplicate line {line.freq_hz} Hz "
                                f"(same as lines.{seen[key]}); merge the targets into one line")
            seen[key] = i
        return self

    def freqs_hz(self) -> np.ndarray:
        """Line frequencies, Hz, shape (L,)."""
        return np.array([ln.freq_hz for ln in self.lines])

    def targets_si(self) -> np.ndarray:
        """Target phasors, SI (m/s^2, rad/s^2), complex (L, 6): amp * exp(j phase)."""
        amp = np.array([ln.targets_operator() for ln in self.lines]) * AXIS_SCALE
        ph = np.array([ln.phases_rad() for ln in self.lines])
        result: np.ndarray = amp * np.exp(1j * ph)
        return result


def _error_from_validation(exc: ValidationError) -> SpecError:
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"])
    ctx = err.get("ctx", {}).get("error")
    if isinstance(ctx, SpecError):
        return SpecError(ctx.field, ctx.message)
    got = err.get("input")
    got_s = "" if isinstance(got, dict | list) else f" (got {got!r})"
    return SpecError(loc, f"{err['msg']}{got_s}")


def parse_spec(data: dict[str, Any] | str) -> TestSpec:
    """A TestSpec from a dict or JSON text; SpecError naming the first bad field."""
    try:
        if isinstance(data, str):
            return TestSpec.model_validate_json(data)
        return TestSpec.model_validate(data)
    except ValidationError as exc:
        raise _error_from_validation(exc) from None


def _merge(defaults: dict[str, Any], row: dict[str, Any]) -> dict[str, Any]:
    out = dict(defaults)
    for key, val in row.items():
        if isinstance(val, dict) and isinstance(out.get(key), dict):
            out[key] = {**out[key], **val}
        else:
            out[key] = val
    return out


_S = TypeVar("_S")


def specs_from_toml(text: str, where: str, parse: Callable[[dict[str, Any]], _S]
                    ) -> list[_S]:
    """One test (top-level table) or a preset ([defaults] + [[rows]]), each table parsed
    by `parse` (parse_spec; proto.sweepspec.parse_any also takes sweeps)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError("", f"{where}: not valid TOML: {exc}") from None
    if "rows" not in data:
        return [parse(data)]
    extra = set(data) - {"rows", "defaults", "preset", "description"}
    if extra:
        raise SpecError(sorted(extra)[0], f"{where}: unknown preset key")
    defaults = data.get("defaults", {})
    specs = []
    for i, row in enumerate(data["rows"]):
        try:
            specs.append(parse(_merge(defaults, row)))
        except SpecError as exc:
            raise SpecError(f"rows.{i}.{exc.field}", exc.message) from None
    names = [getattr(s, "name", "") for s in specs]
    for i, name in enumerate(names):
        if names.index(name) != i:
            raise SpecError(f"rows.{i}.name", f"duplicate test name {name!r}")
    return specs


def tests_from_toml(text: str, where: str = "spec") -> list[TestSpec]:
    """One test (top-level table) or a preset ([defaults] + [[rows]]) as a list of specs."""
    return specs_from_toml(text, where, parse_spec)


tests_from_toml.__test__ = False  # type: ignore[attr-defined]  # not a pytest test


def preset_names() -> list[str]:
    """Names of the bundled presets (file stems in proto/presets)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def load_tests(spec: str | Path) -> list[TestSpec]:
    """Specs from a TOML file path or a bundled preset name (e.g. "paper-table3")."""
    path = preset_path(spec)
    return tests_from_toml(path.read_text(), str(path))


def preset_path(spec: str | Path) -> Path:
    """The TOML file of a path or a bundled preset name; SpecError if neither."""
    path = Path(spec)
    if not path.suffix and (PRESET_DIR / f"{spec}.toml").exists():
        path = PRESET_DIR / f"{spec}.toml"
    if not path.exists():
        raise SpecError("", f"{spec}: neither a file nor a preset ({', '.join(preset_names())})")
    return path


# --- rig-dependent checks (pure; the controller and the UI both call them) ----------------


def check_for_rig(spec: TestSpec, band_hz: Sequence[float], max_lines: int = MAX_LINES
                  ) -> list[SpecIssue]:
    """Band and task-budget problems of `spec` on a rig with usable band `band_hz`."""
    issues = []
    lo, hi = float(band_hz[0]), float(band_hz[1])
    if len(spec.lines) > max_lines:
        issues.append(SpecIssue(field="lines", message=f"{len(spec.lines)} lines; the task "
                                f"synthesises at most {max_lines}"))
    for i, line in enumerate(spec.lines):
        if not lo <= line.freq_hz <= hi:
            issues.append(SpecIssue(field=f"lines.{i}.freq_hz", message=f"{line.freq_hz} Hz "
                                    f"outside the rig's band [{lo}, {hi}] Hz"))
    return issues


def check_drive_limits(freqs_hz: np.ndarray, force_n: np.ndarray, targets_si: np.ndarray,
                       jacobian: np.ndarray, limits: LegLimits, margin: float = 1.0,
                       source: str = "") -> list[SpecIssue]:
    """Predicted peak force, RMS force, stroke and speed per leg against the limits.

    freqs_hz (L,); force_n (L, 6) complex leg force phasors, N; targets_si (L, 6) complex
    pose accelerations at O; jacobian (6, 6) leg rate per pose rate. The pose amplitude of
    a line is -A / w^2, its leg displacement J q. Peaks add over lines (worst phase).
    Every violation is an issue: one per leg and quantity, naming the line contributing
    most (see check_leg_peaks); `source` says what predicted it (e.g. "model FRF").

    `margin` (<= 1) derates the instantaneous limits (peak force, stroke, speed), which
    a prediction from an imperfect FRF must not reach. The RMS force is checked against
    the continuous (thermal) rating itself: that rating is already a derated long-term
    limit, and the paper's own Table 3 row y 10 Hz 95 mg needs 14.4 N RMS of 16 N.
    """
    w = 2 * math.pi * np.asarray(freqs_hz, dtype=float)
    leg_disp = (jacobian @ (-targets_si / (w**2)[:, None]).T).T  # (L, 6) m
    return check_leg_peaks(freqs_hz, force_n, leg_disp, limits, margin, source)


def check_leg_peaks(freqs_hz: np.ndarray, force_n: np.ndarray, leg_disp_m: np.ndarray,
                    limits: LegLimits, margin: float = 1.0, source: str = "",
                    field: str = "lines", force_peak_n: np.ndarray | None = None,
                    line_offset: int = 0) -> list[SpecIssue]:
    """Every leg whose predicted peak force, RMS force, stroke or speed exceeds its limit.

    freqs_hz (L,); force_n (L, 6) and leg_disp_m (L, 6) phasors (N, m) of one excitation
    (a test's drive or an identification sub-block). Peaks are the worst-phase sum over
    lines, unless force_peak_n (6,) N gives the force's real peak (a Schroeder multisine's
    is far below the sum); the RMS force is sqrt(sum |F|^2 / 2). Each issue names the
    leg, the line contributing most (field "<field>.<line>", line counted from
    line_offset), the value and the limit.
    """
    freqs = np.asarray(freqs_hz, dtype=float)
    w = 2 * math.pi * freqs
    f_abs, d_abs = np.abs(force_n), np.abs(leg_disp_m)
    f_peak = f_abs.sum(axis=0) if force_peak_n is None else np.asarray(force_peak_n, float)
    checks = [
        ("peak force", f_abs, f_peak, limits.peak_force_n * margin, "N"),
        ("leg stroke", d_abs, d_abs.sum(axis=0), limits.stroke_m * margin, "m"),
        ("leg speed", d_abs * w[:, None], (d_abs * w[:, None]).sum(axis=0),
         limits.max_speed_m_s * margin, "m/s"),
        ("RMS force", 0.5 * f_abs**2, np.sqrt(0.5 * (f_abs**2).sum(axis=0)),
         limits.continuous_force_n, "N"),
    ]
    prefix, issues = f"{source}: " if source else "", []
    for what, per_line, total, limit, unit in checks:
        for leg in np.flatnonzero(total > limit):
            i = int(np.argmax(per_line[:, leg]))
            line = i + line_offset
            share = (f"contributes {per_line[i, leg]:.4g} {unit}" if what != "RMS force"
                     else f"{f_abs[i, leg]:.4g} N amplitude")
            issues.append(SpecIssue(
                field=f"{field}.{line}" if what != "RMS force" else field,
                message=(f"{prefix}leg {leg + 1}: predicted {what} {total[leg]:.4g} {unit} "
                         f"exceeds the limit {limit:.4g} {unit} (line {line}, "
                         f"{freqs[i]:g} Hz, {share})"),
                leg=int(leg + 1), line=line, freq_hz=float(freqs[i]), quantity=what,
                predicted=float(total[leg]), limit=float(limit), unit=unit, source=source))
    return issues


def issues_text(issues: Sequence[SpecIssue]) -> str:
    """All issues in one refusal text: the message alone for one, numbered for several."""
    if len(issues) == 1:
        return issues[0].message
    return f"{len(issues)} problems: " + "; ".join(
        f"({n}) {iss.message}" for n, iss in enumerate(issues, 1))


def issues_data(issues: Sequence[SpecIssue]) -> list[dict[str, Any]]:
    """The issues as JSON-ready dicts (keys of SpecIssue; None where not a limit)."""
    return [iss.model_dump() for iss in issues]
