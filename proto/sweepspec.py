"""Sine-sweep test specifications (`mode = "sweep"`): what a closed-loop sweep asks.

A `SweepSpec` is a frozen pydantic model beside the line tests' `TestSpec` (same rules:
extra keys refused, operator units in field names, SI inside via `reference_si`). The
sweep moves one sine through [start_hz, end_hz] on every axis of its reference profile
at once, linearly (Hz/s) or logarithmically (octaves/min), or in a given duration per
pass; `direction` "up", "down" or "up-down" (one up and one down pass per sweep) and
`sweeps` repeats. The reference of an axis is a list of breakpoints (frequency Hz,
amplitude in mg or mrad/s^2), interpolated linearly in log-log ("loglog", as sine
controllers do) or held constant from each breakpoint to the next ("step"); outside the
breakpoints the end values hold.

Bands are in dB around the (notched) reference of every axis with a reference: outside
+/- alarm_db an alarm, outside +/- abort_db a ramp-down. An axis without a reference is a
cross axis: its response, in dB of the largest reference of its kind (the other kind
through offaxis_ref_radius_m), should stay below cross_axis_alarm_db.

Notching (`notching`): limit profiles against frequency, where the reference is lowered
on every axis together (the report marks where): `leg_force_n`, the peak leg force (N),
so that no leg's commanded force exceeds it; `response`, per response channel (an axis
x..rz, or a DAQ channel of the rig: its acceleration along its direction at its
position, the top plate moving rigidly), its peak amplitude in the axis's operator unit
(mg for x, y, z and channels, mrad/s^2 for rx, ry, rz), so that the channel's tracked
amplitude stays within it.

refine_frf: refine the inverse FRF online, per frequency, from the loop's estimates, for
the passes after the first (controller core sweep_refine.py, with its guard).
compression: the fraction of the measured error (beyond the noise) the loop removes per
control update (1: all of it at once, deadbeat; smaller: slower and steadier through
lightly damped modes, where the identified FRF is least accurate).

Rig checks (`check_sweep_for_rig`, `check_sweep_drive`) name every problem as a
`SpecIssue` (proto.testspec), as the line tests do.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from microvib.proto.messages import AXES, ChannelInfo, LegLimits
from microvib.proto.testspec import (
    AXIS_SCALE,
    MG_M_S2,
    IdentSpec,
    SpecError,
    SpecIssue,
    TestSpec,
    _error_from_validation,
    parse_spec,
    preset_path,
    specs_from_toml,
)

Freq = Annotated[float, Field(gt=0.0, le=5000.0, allow_inf_nan=False)]
Axis = Literal["x", "y", "z", "rx", "ry", "rz"]
SWEEP_GRID_PER_OCTAVE = 48  # prediction and drive-table resolution (1.5 % steps)
NOTCHED_DB = 0.1  # a profile point is notched where its reference was lowered by more


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Breakpoint(_Frozen):
    """One point of a profile: frequency (Hz) and peak amplitude in the axis's operator
    unit (mg for x, y, z; mrad/s^2 for rx, ry, rz), or N for a leg-force limit."""

    freq_hz: Freq
    amp: Annotated[float, Field(gt=0.0, le=1e6, allow_inf_nan=False)]


def _ascending(points: Sequence[Breakpoint], where: str) -> None:
    for i in range(1, len(points)):
        if points[i].freq_hz <= points[i - 1].freq_hz:
            raise SpecError(f"{where}.{i}.freq_hz", f"breakpoints must ascend in frequency "
                            f"({points[i].freq_hz} Hz after {points[i - 1].freq_hz} Hz)")


def interpolate(points: Sequence[Breakpoint], freqs_hz: np.ndarray, how: str = "loglog"
                ) -> np.ndarray:
    """Profile amplitude at freqs_hz (n,): log-log linear between breakpoints, or held
    from each breakpoint ("step"); the end values beyond the breakpoints."""
    f = np.asarray(freqs_hz, float)
    fb = np.array([p.freq_hz for p in points])
    ab = np.array([p.amp for p in points])
    if how == "step":
        idx = np.clip(np.searchsorted(fb, f, side="right") - 1, 0, len(fb) - 1)
        out: np.ndarray = ab[idx]
        return out
    out = 10.0 ** np.interp(np.log10(f), np.log10(fb), np.log10(ab))
    return out


class AxisProfile(_Frozen):
    """The reference of one axis: breakpoints in its operator unit, a phase (degrees,
    relative to the drive's sine) and how to interpolate between the breakpoints."""

    axis: Axis
    breakpoints: Annotated[list[Breakpoint], Field(min_length=1, max_length=64)]
    interpolation: Literal["loglog", "step"] = "loglog"
    phase_deg: Annotated[float, Field(ge=-360.0, le=360.0, allow_inf_nan=False)] = 0.0

    @model_validator(mode="after")
    def _order(self) -> AxisProfile:
        _ascending(self.breakpoints, "breakpoints")
        return self


class ResponseLimit(_Frozen):
    """A limit profile on a response channel: `channel` an axis (x..rz) or the name of a
    DAQ channel of the rig; `limit` breakpoints (frequency Hz, peak amplitude in mg, or
    mrad/s^2 for rx, ry, rz), log-log interpolated."""

    channel: Annotated[str, Field(min_length=1, max_length=64)]
    limit: Annotated[list[Breakpoint], Field(min_length=1, max_length=64)]

    @model_validator(mode="after")
    def _order(self) -> ResponseLimit:
        _ascending(self.limit, "limit")
        return self

    def unit_si(self) -> float:
        """SI per operator unit of the limit (m/s^2 per mg, or rad/s^2 per mrad/s^2)."""
        return AXIS_SCALE[AXES.index(self.channel)] if self.channel in AXES else MG_M_S2

    def unit_name(self) -> str:
        """The SI unit of the channel's amplitude."""
        return "rad/s^2" if self.channel in AXES[3:] else "m/s^2"


class NotchSpec(_Frozen):
    """Notching: the leg-force limit profile (peak N per leg against frequency, log-log
    interpolated) and the response limits (ResponseLimit), at least one of them."""

    leg_force_n: Annotated[list[Breakpoint], Field(max_length=64)] = []
    response: Annotated[list[ResponseLimit], Field(max_length=6)] = []

    @model_validator(mode="after")
    def _order(self) -> NotchSpec:
        if not self.leg_force_n and not self.response:
            raise SpecError("leg_force_n", "notching needs a limit: leg_force_n or response")
        _ascending(self.leg_force_n, "leg_force_n")
        names = [r.channel for r in self.response]
        for i, n in enumerate(names):
            if names.index(n) != i:
                raise SpecError(f"response.{i}.channel", f"channel {n} given twice")
        return self

    def limit_names(self) -> list[str]:
        """The limit channels in profile order: "leg_force" first when given, then the
        response channels."""
        return ["leg_force"] * bool(self.leg_force_n) + [r.channel for r in self.response]

    def limit_units(self) -> list[str]:
        """The SI units of limit_names's channels."""
        return (["N"] if self.leg_force_n else []) + [r.unit_name() for r in self.response]


class SweepSpec(_Frozen):
    """A closed-loop sine sweep. Times in s, frequencies in Hz, bands in dB.

    rate: exactly one of rate_oct_min (log spacing), rate_hz_s (lin spacing) or
    duration_s (per pass, either spacing). ramp_s: cosine ramp up at the first frequency
    and down at the last. settle_s: at the first frequency before the first pass, for the
    loop to converge (extended by the controller while a mode there rings).
    tracking_cycles / tracking_min_s: the tracking filter's window, the longer of this many
    cycles of the drive frequency (bandwidth proportional to frequency) and this time.
    """

    __test__ = False

    mode: Literal["sweep"]
    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]
    description: str = ""
    start_hz: Freq
    end_hz: Freq
    spacing: Literal["log", "lin"] = "log"
    rate_oct_min: Annotated[float, Field(gt=0.0, le=100.0)] | None = None
    rate_hz_s: Annotated[float, Field(gt=0.0, le=1000.0)] | None = None
    duration_s: Annotated[float, Field(gt=0.0, le=36000.0)] | None = None
    direction: Literal["up", "down", "up-down"] = "up"
    sweeps: Annotated[int, Field(ge=1, le=100)] = 1
    profile: Annotated[list[AxisProfile], Field(min_length=1, max_length=6)]
    alarm_db: Annotated[float, Field(gt=0.0, le=20.0)] = 1.0
    abort_db: Annotated[float, Field(gt=0.0, le=40.0)] = 3.0
    cross_axis_alarm_db: Annotated[float, Field(ge=-80.0, le=20.0)] = -20.0
    notching: NotchSpec | None = None
    compression: Annotated[float, Field(gt=0.0, le=1.0)] = 0.5
    refine_frf: bool = False  # keep what the loop learns per frequency for later passes
    ramp_s: Annotated[float, Field(ge=0.01, le=60.0)] = 1.0
    settle_s: Annotated[float, Field(ge=0.0, le=60.0)] = 2.0
    tracking_cycles: Annotated[float, Field(ge=1.0, le=100.0)] = 6.0
    tracking_min_s: Annotated[float, Field(ge=0.01, le=10.0)] = 0.1
    identification: IdentSpec = IdentSpec(method="multisine")
    peak_abort_mg: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = None
    peak_abort_mrad_s2: Annotated[float, Field(gt=0.0, allow_inf_nan=False)] | None = None

    @model_validator(mode="after")
    def _consistent(self) -> SweepSpec:
        if self.end_hz <= self.start_hz:
            raise SpecError("end_hz", f"must be above start_hz ({self.start_hz} Hz); "
                            "direction = \"down\" sweeps from end_hz to start_hz")
        given = [n for n in ("rate_oct_min", "rate_hz_s", "duration_s")
                 if getattr(self, n) is not None]
        if len(given) != 1:
            raise SpecError(given[1] if len(given) > 1 else "rate_oct_min",
                            "give exactly one of rate_oct_min, rate_hz_s, duration_s")
        if self.rate_oct_min is not None and self.spacing != "log":
            raise SpecError("rate_oct_min", "octaves per minute need spacing = \"log\"")
        if self.rate_hz_s is not None and self.spacing != "lin":
            raise SpecError("rate_hz_s", "Hz per second needs spacing = \"lin\"")
        if self.abort_db < self.alarm_db:
            raise SpecError("abort_db", f"must be >= alarm_db ({self.alarm_db})")
        axes = [p.axis for p in self.profile]
        for i, a in enumerate(axes):
            if axes.index(a) != i:
                raise SpecError(f"profile.{i}.axis", f"axis {a} given twice")
        if self.identification.method != "multisine":
            raise SpecError("identification.method", "a sweep identifies its whole band: "
                            "\"multisine\"")
        return self

    # --- derived quantities (SI) -----------------------------------------------------
    def freqs_hz(self) -> np.ndarray:
        """The band the FRF must cover: [start_hz, end_hz], Hz."""
        return np.array([self.start_hz, self.end_hz])

    def pass_s(self) -> float:
        """Duration of one pass, s."""
        if self.duration_s is not None:
            return self.duration_s
        if self.rate_oct_min is not None:
            return 60.0 * math.log2(self.end_hz / self.start_hz) / self.rate_oct_min
        assert self.rate_hz_s is not None
        return (self.end_hz - self.start_hz) / self.rate_hz_s

    def passes(self) -> list[tuple[float, float]]:
        """(from Hz, to Hz) of every pass in order."""
        up, down = (self.start_hz, self.end_hz), (self.end_hz, self.start_hz)
        one = {"up": [up], "down": [down], "up-down": [up, down]}[self.direction]
        return one * self.sweeps

    def axis_index(self) -> list[int]:
        """The axes with a reference, indices into AXES, in profile order."""
        return [AXES.index(p.axis) for p in self.profile]

    def reference_si(self, freqs_hz: np.ndarray) -> np.ndarray:
        """Reference phasors (n, 6) complex, SI (m/s^2, rad/s^2); zero on cross axes."""
        f = np.atleast_1d(np.asarray(freqs_hz, float))
        out = np.zeros((len(f), 6), complex)
        for p in self.profile:
            a = AXES.index(p.axis)
            amp = interpolate(p.breakpoints, f, p.interpolation) * AXIS_SCALE[a]
            out[:, a] = amp * np.exp(1j * math.radians(p.phase_deg))
        return out

    def targets_si(self) -> np.ndarray:
        """The reference at start_hz and end_hz, (2, 6) complex SI (run documents)."""
        return self.reference_si(self.freqs_hz())

    def force_limit_n(self, freqs_hz: np.ndarray) -> np.ndarray | None:
        """The leg-force limit (n,) N at freqs_hz, or None without one."""
        if self.notching is None or not self.notching.leg_force_n:
            return None
        return interpolate(self.notching.leg_force_n, np.asarray(freqs_hz, float))

    def grid_hz(self, per_octave: int = SWEEP_GRID_PER_OCTAVE) -> np.ndarray:
        """Log-spaced frequencies over the band, ends included (predictions, tables)."""
        n = max(2, math.ceil(per_octave * math.log2(self.end_hz / self.start_hz)) + 1)
        return np.geomspace(self.start_hz, self.end_hz, n)


AnySpec = TestSpec | SweepSpec


def parse_any(data: dict[str, Any] | str) -> AnySpec:
    """A TestSpec or (mode = "sweep") a SweepSpec from a dict or JSON text; SpecError
    naming the first bad field."""
    raw = data
    if isinstance(data, str):
        try:
            raw = json.loads(data)
        except ValueError as exc:
            raise SpecError("", f"not valid JSON: {exc}") from None
    if not (isinstance(raw, dict) and raw.get("mode") == "sweep"):
        return parse_spec(data)
    try:
        return SweepSpec.model_validate(raw)
    except ValidationError as exc:
        raise _error_from_validation(exc) from None


# --- rig-dependent checks -----------------------------------------------------------------


def response_gain(channel: str, channels: Sequence[ChannelInfo]) -> np.ndarray | None:
    """(6,) the response channel's amplitude per 6-DOF acceleration at O (SI): a unit
    vector for an axis, [d, r x d] for a DAQ channel at r (m) along d (the top plate
    moving rigidly: d . (a + alpha x r)); None for an unknown channel."""
    out: np.ndarray | None = np.eye(6)[AXES.index(channel)] if channel in AXES else None
    for ch in channels if out is None else []:
        if ch.name == channel:
            d, r = np.asarray(ch.direction, float), np.asarray(ch.position_m, float)
            out = np.concatenate([d, np.cross(r, d)])
    return out


def response_gains(spec: SweepSpec, channels: Sequence[ChannelInfo]
                   ) -> list[tuple[ResponseLimit, np.ndarray]]:
    """The spec's response limits with their gains (response_gain; unknown ones left out:
    check_sweep_for_rig names them)."""
    pairs = [(r, response_gain(r.channel, channels))
             for r in (spec.notching.response if spec.notching is not None else [])]
    return [(r, g) for r, g in pairs if g is not None]


def check_sweep_for_rig(spec: SweepSpec, band_hz: Sequence[float], limits: LegLimits,
                        channels: Sequence[ChannelInfo] = ()) -> list[SpecIssue]:
    """The band, a notching limit beyond the actuators' peak force, a response limit on
    a channel the rig does not have."""
    lo, hi = float(band_hz[0]), float(band_hz[1])
    issues = [SpecIssue(field=name, message=f"{name} {f} Hz outside the rig's band "
                        f"[{lo}, {hi}] Hz")
              for name, f in (("start_hz", spec.start_hz), ("end_hz", spec.end_hz))
              if not lo - 1e-9 <= f <= hi + 1e-9]
    if spec.notching is not None:
        for i, p in enumerate(spec.notching.leg_force_n):
            if p.amp > limits.peak_force_n:
                issues.append(SpecIssue(
                    field=f"notching.leg_force_n.{i}.amp",
                    message=f"notching limit {p.amp:g} N above the legs' peak force "
                    f"{limits.peak_force_n:g} N (allowed 0 < amp <= {limits.peak_force_n:g})"))
        names = list(AXES) + [c.name for c in channels]
        for i, r in enumerate(spec.notching.response):
            if r.channel not in names:
                issues.append(SpecIssue(
                    field=f"notching.response.{i}.channel", message=f"response channel "
                    f"{r.channel!r} not an axis or a channel of the rig (allowed: "
                    f"{', '.join(names)})"))
    return issues


def check_sweep_drive(spec: SweepSpec, freqs_hz: np.ndarray, h_inv: np.ndarray,
                      jacobian: np.ndarray, limits: LegLimits, margin: float = 1.0,
                      source: str = "", channels: Sequence[ChannelInfo] = ()
                      ) -> tuple[list[SpecIssue], dict[str, Any]]:
    """The sweep's drive F(f) = H^-1(f) A(f) over freqs_hz (n,) (h_inv (n, 6, 6)) against
    the leg limits, with notching applied where the spec has it: every leg and quantity
    (peak force, RMS force, stroke, speed) over its limit, at the frequency where it is
    worst (a response limit's notch predicted as the loop would hold it: the channel's
    reference within its limit). Returns (issues, prediction {"source", "peak_force_n"
    (6,), "stroke_m" (6,), "speed_m_s" (6,), "notched_hz" [lo, hi] or []})."""
    f = np.asarray(freqs_hz, float)
    ref = spec.reference_si(f)
    force = np.einsum("nij,nj->ni", h_inv, ref)  # (n, 6) N
    scale = np.ones(len(f))
    lim = spec.force_limit_n(f)
    if lim is not None:
        scale = np.minimum(1.0, lim / np.maximum(np.abs(force).max(axis=1), 1e-300))
    for r, g in response_gains(spec, channels):  # a response held to its limit
        resp = np.abs(ref @ g)
        rlim = interpolate(r.limit, f) * r.unit_si()
        scale = np.minimum(scale, np.where(resp > 0, rlim / np.maximum(resp, 1e-300), 1.0))
    force = force * scale[:, None]
    w = 2 * np.pi * f
    disp = np.abs(jacobian @ (-(ref * scale[:, None]) / (w**2)[:, None]).T).T  # (n, 6) m
    fa = np.abs(force)
    checks = [("peak force", fa, limits.peak_force_n * margin, "N"),
              ("RMS force", fa / math.sqrt(2.0), limits.continuous_force_n, "N"),
              ("leg stroke", disp, limits.stroke_m * margin, "m"),
              ("leg speed", disp * w[:, None], limits.max_speed_m_s * margin, "m/s")]
    prefix, issues = f"{source}: " if source else "", []
    for what, val, limit, unit in checks:
        for leg in np.flatnonzero(val.max(axis=0) > limit):
            i = int(np.argmax(val[:, leg]))
            issues.append(SpecIssue(
                field="profile", message=f"{prefix}leg {leg + 1}: predicted {what} "
                f"{val[i, leg]:.4g} {unit} at {f[i]:.4g} Hz exceeds the limit {limit:.4g} "
                f"{unit} (lower the profile there, or notch)", leg=int(leg + 1),
                freq_hz=float(f[i]), quantity=what, predicted=float(val[i, leg]),
                limit=float(limit), unit=unit, source=source))
    notched = f[scale < 1.0]
    pred = {"source": source, "peak_force_n": fa.max(axis=0).tolist(),
            "stroke_m": disp.max(axis=0).tolist(),
            "speed_m_s": (disp * w[:, None]).max(axis=0).tolist(),
            "notched_hz": [float(notched.min()), float(notched.max())] if notched.size else []}
    return issues, pred


def load_any(spec: str | Path) -> list[AnySpec]:
    """Specs (line tests or sweeps) from a TOML file path or a bundled preset name."""
    path = preset_path(spec)
    return specs_from_toml(path.read_text(), str(path), parse_any)
