"""Editor validation on the UI server: every problem as (field, message), nothing sent.

Static checks are the TestSpec model's own (`proto/testspec.py`); rig-dependent checks are
`check_for_rig` (band, line budget) and `check_drive_limits` (peak force, RMS force, stroke,
speed) fed with the drive that the FRF the UI already holds predicts, F = H^-1 A per line.
No command goes to the controller for any of this, so invalid input never reaches it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydantic import ValidationError

from microvib.proto import messages as m
from microvib.proto.testspec import (
    TARGET_FIELDS,
    SpecError,
    TestSpec,
    check_drive_limits,
    check_for_rig,
)

REL_MATCH = 1e-6  # an FRF line within this relative distance is the same frequency
RCOND = 1e-6  # pseudo-inverse cut-off relative to the largest singular value


@dataclass(frozen=True)
class FieldIssue:
    """One problem: the dotted field path of the culprit (as in the editor) and why."""

    field: str
    message: str


@dataclass(frozen=True)
class FrfTable:
    """An FRF as arrays: freqs_hz (F,), h (F, 6, 6) complex, DOF i per unit force on leg j."""

    freqs_hz: np.ndarray
    h: np.ndarray


def static_issues(data: object) -> tuple[TestSpec | None, list[FieldIssue]]:
    """Validate editor data with the TestSpec model; every error, not only the first."""
    try:
        return TestSpec.model_validate(data), []
    except ValidationError as exc:
        return None, [_issue(err) for err in exc.errors()]


def _issue(err: dict) -> FieldIssue:  # type: ignore[type-arg]
    ctx = err.get("ctx", {}).get("error")
    if isinstance(ctx, SpecError):
        return FieldIssue(ctx.field, ctx.message)
    loc = ".".join(str(p) for p in err["loc"])
    msg = str(err["msg"])
    if isinstance(ctx, ValueError) and msg.startswith("Value error, "):
        msg = msg.removeprefix("Value error, ")
    got = err.get("input")
    if isinstance(got, str | int | float) and err["type"] != "missing":
        msg += f" (got {got!r})"
    return FieldIssue(loc, msg)


def frf_at(frf: FrfTable, freq_hz: float) -> np.ndarray | None:
    """H at freq_hz (6, 6) complex: the identified line, or linear interpolation between
    the two neighbouring lines; None outside the identified range."""
    f = frf.freqs_hz
    if f.size == 0:
        return None
    i = int(np.argmin(np.abs(f - freq_hz)))
    if abs(f[i] - freq_hz) <= REL_MATCH * max(freq_hz, 1.0):
        return frf.h[i]
    if freq_hz < f.min() or freq_hz > f.max():
        return None
    hi = int(np.searchsorted(f, freq_hz))
    lo = hi - 1
    t = (freq_hz - f[lo]) / (f[hi] - f[lo])
    return (1 - t) * frf.h[lo] + t * frf.h[hi]


def predicted_force(spec: TestSpec, frf: FrfTable) -> tuple[np.ndarray, list[int]]:
    """Leg force phasors F = H^-1 A (L, 6) complex N for the lines the FRF covers, and the
    indices of the lines it does not cover (their forces are left at zero)."""
    targets = spec.targets_si()
    force = np.zeros((len(spec.lines), m.N_LEGS), dtype=complex)
    missing = []
    for i, line in enumerate(spec.lines):
        h = frf_at(frf, line.freq_hz)
        if h is None:
            missing.append(i)
            continue
        force[i] = np.linalg.pinv(h, rcond=RCOND) @ targets[i]
    return force, missing


def _blame_axis(spec: TestSpec, frf: FrfTable, line: int) -> str:
    """The target field of `line` that contributes most to any leg's force."""
    h = frf_at(frf, spec.lines[line].freq_hz)
    targets = spec.targets_si()[line]
    if h is None:
        return f"lines.{line}"
    contrib = np.abs(np.linalg.pinv(h, rcond=RCOND) * targets[None, :])  # (leg, axis)
    return f"lines.{line}.{TARGET_FIELDS[int(np.argmax(contrib.max(axis=0)))]}"


def rig_issues(spec: TestSpec, info: m.PlantInfo | None, frf: FrfTable | None,
               max_lines: int | None = None) -> tuple[list[FieldIssue], list[str]]:
    """Rig-dependent problems of a valid spec, and notes on what could not be checked."""
    notes: list[str] = []
    if info is None:
        return [], ["no plant description yet: band and force limits not checked"]
    kw = {"max_lines": max_lines} if max_lines else {}
    issues = [FieldIssue(i.field, i.message) for i in check_for_rig(spec, info.band_hz, **kw)]
    if frf is None:
        notes.append("no FRF yet: predicted forces are checked after identification")
        return issues, notes
    force, missing = predicted_force(spec, frf)
    if missing:
        notes.append("FRF does not cover line(s) " + ", ".join(f"lines.{i}" for i in missing)
                     + ": their forces are checked after identification")
    jac = info.jacobian_array()
    for iss in check_drive_limits(spec.freqs_hz(), force, spec.targets_si(), jac, info.limits):
        field = iss.field
        parts = field.split(".")
        if len(parts) == 2 and parts[0] == "lines" and "force" in iss.message:
            field = _blame_axis(spec, frf, int(parts[1]))
        issues.append(FieldIssue(field, iss.message))
    return issues, notes


def validate(data: object, info: m.PlantInfo | None, frf: FrfTable | None,
             max_lines: int | None = None
             ) -> tuple[TestSpec | None, list[FieldIssue], list[str]]:
    """Static, then rig-dependent validation. The spec is None when there is any issue."""
    spec, issues = static_issues(data)
    if spec is None:
        return None, issues, []
    rig, notes = rig_issues(spec, info, frf, max_lines)
    return (None if rig else spec), rig, notes


def frf_table(msg: m.FrfMsg) -> FrfTable:
    """FrfMsg (wire) -> FrfTable, sorted by frequency."""
    f = np.asarray(msg.freqs_hz, dtype=float)
    order = np.argsort(f)
    return FrfTable(freqs_hz=f[order], h=msg.h_array()[order])


def issues_json(issues: Sequence[FieldIssue]) -> list[dict[str, str]]:
    return [{"field": i.field, "message": i.message} for i in issues]
