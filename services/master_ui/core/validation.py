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
from pydantic_core import ErrorDetails

from microvib.proto import messages as m
from microvib.proto.sweepspec import (
    AnySpec,
    SweepSpec,
    check_sweep_drive,
    check_sweep_for_rig,
)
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


def static_any(data: object) -> tuple[AnySpec | None, list[FieldIssue]]:
    """static_issues for a line test or (mode = "sweep") a SweepSpec: every error of the
    model named by its dotted path (profile.0.breakpoints.1.amp, notching.response.0...)."""
    if not (isinstance(data, dict) and data.get("mode") == "sweep"):
        return static_issues(data)
    try:
        return SweepSpec.model_validate(data), []
    except ValidationError as exc:
        return None, [_issue(err) for err in exc.errors()]


def _issue(err: ErrorDetails) -> FieldIssue:
    ctx = err.get("ctx", {}).get("error")
    loc = ".".join(str(p) for p in err["loc"])
    if isinstance(ctx, SpecError):  # a nested model's rule names its field inside it
        return FieldIssue(".".join(p for p in (loc, ctx.field) if p), ctx.message)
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
        line: np.ndarray = frf.h[i]
        return line
    if freq_hz < f.min() or freq_hz > f.max():
        return None
    hi = int(np.searchsorted(f, freq_hz))
    lo = hi - 1
    t = (freq_hz - f[lo]) / (f[hi] - f[lo])
    between: np.ndarray = (1 - t) * frf.h[lo] + t * frf.h[hi]
    return between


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


def sweep_issues(data: dict[str, object], info: m.PlantInfo | None,
                 frf: FrfTable | None = None
                 ) -> tuple[SweepSpec | None, list[FieldIssue], list[str]]:
    """A sweep's validation: the model's every error, then the band and the notching
    limits on the rig, then the drive over the band against the leg limits when the FRF
    the UI holds covers the band (the controller checks it again at Load, from its FRF
    or the rig's model)."""
    spec, issues = static_any(data)
    if not isinstance(spec, SweepSpec):
        return None, issues, []
    if info is None:
        return spec, [], ["no plant description yet: band and force limits not checked"]
    rig = [FieldIssue(i.field, i.message) for i in
           check_sweep_for_rig(spec, info.band_hz, info.limits, info.channels)]
    if any(i.field in ("start_hz", "end_hz") for i in rig):
        return None, rig, []
    grid = spec.grid_hz()
    if frf is None or frf.freqs_hz.size == 0 or frf.freqs_hz[0] > grid[0] * (1 + REL_MATCH) \
            or frf.freqs_hz[-1] < grid[-1] * (1 - REL_MATCH):
        return (None if rig else spec), rig, [
            "the FRF here does not cover the band: the drive is checked at Load"]
    h_inv = np.stack([np.linalg.pinv(frf_at(frf, f), rcond=RCOND)  # type: ignore[arg-type]
                      for f in np.clip(grid, frf.freqs_hz[0], frf.freqs_hz[-1])])
    more, _ = check_sweep_drive(spec, grid, h_inv, info.jacobian_array(), info.limits,
                                source="identified FRF", channels=info.channels)
    rig += [FieldIssue(i.field, i.message) for i in more]
    return (None if rig else spec), rig, []


def validate(data: object, info: m.PlantInfo | None, frf: FrfTable | None,
             max_lines: int | None = None
             ) -> tuple[TestSpec | SweepSpec | None, list[FieldIssue], list[str]]:
    """Static, then rig-dependent validation, every problem at once: when some fields are
    bad, the checks that need a whole spec (bands, duplicates, band of the rig, predicted
    forces) still run on what remains of it (`salvage`). The spec is None on any issue.
    A sweep (mode = "sweep") goes to sweep_issues."""
    if isinstance(data, dict) and data.get("mode") == "sweep":
        return sweep_issues(data, info, frf)
    spec, issues = static_issues(data)
    if spec is None:
        part, more, lines = salvage(data, issues)
        issues = _unique(issues + more)
        if part is None:
            return None, issues, []
        rig, notes = rig_issues(part, info, frf, max_lines)
        return None, _unique(issues + [_remap(i, lines) for i in rig]), notes
    rig, notes = rig_issues(spec, info, frf, max_lines)
    return (None if rig else spec), rig, notes


def _unique(issues: list[FieldIssue]) -> list[FieldIssue]:
    return list(dict.fromkeys(issues))


def _line_of(field: str) -> int | None:
    parts = field.split(".")
    return int(parts[1]) if len(parts) > 1 and parts[0] == "lines" and parts[1].isdigit() \
        else None


def _remap(issue: FieldIssue, lines: list[int]) -> FieldIssue:
    """An issue of the salvaged spec, named by the editor's line index."""
    i = _line_of(issue.field)
    if i is None or i >= len(lines):
        return issue
    parts = issue.field.split(".")
    parts[1] = str(lines[i])
    field = ".".join(parts)
    msg = issue.message
    if i != lines[i]:
        msg = msg.replace(f"lines.{i}", f"lines.{lines[i]}").replace(f"(line {i},",
                                                                     f"(line {lines[i]},")
    return FieldIssue(field, msg)


_PLACEHOLDER = {"name": "draft"}
_TOGETHER = {"abort_pct": ("alarm_pct", "abort_pct")}  # checked against each other


def salvage(data: object, issues: list[FieldIssue], rounds: int = 8
            ) -> tuple[TestSpec | None, list[FieldIssue], list[int]]:
    """The spec without its bad parts (a bad top-level field falls back to its default, a
    line with a bad field is left out), the problems that only showed once the rest was
    valid, and the editor's index of each line kept. None when nothing valid remains."""
    if not isinstance(data, dict) or not isinstance(data.get("lines"), list):
        return None, [], []
    d = dict(data)
    lines = list(range(len(d["lines"])))
    more: list[FieldIssue] = []
    bad = list(issues)
    for _ in range(rounds):
        drop = {lines.index(i) for f in bad if (i := _line_of(f.field)) is not None
                and i in lines}
        for f in bad:
            key = f.field.split(".")[0]
            if _line_of(f.field) is None and key != "lines":
                for k in _TOGETHER.get(key, (key,)):
                    d.pop(k, None)
                if key in _PLACEHOLDER:  # required: a valid stand-in, not a new issue
                    d[key] = _PLACEHOLDER[key]
        d["lines"] = [ln for j, ln in enumerate(d["lines"]) if j not in drop]
        lines = [i for j, i in enumerate(lines) if j not in drop]
        if not d["lines"]:
            return None, more, lines
        part, found = static_issues(d)
        if part is not None:
            return part, more, lines
        found = [_remap(i, lines) for i in found]
        if all(i in issues or i in more for i in found):
            return None, more, lines  # nothing new and still invalid: give up
        more += [i for i in found if i not in issues and i not in more]
        bad = found
    return None, more, lines


def frf_table(msg: m.FrfMsg) -> FrfTable:
    """FrfMsg (wire) -> FrfTable, sorted by frequency."""
    f = np.asarray(msg.freqs_hz, dtype=float)
    order = np.argsort(f)
    return FrfTable(freqs_hz=f[order], h=msg.h_array()[order])


def issues_json(issues: Sequence[FieldIssue]) -> list[dict[str, str]]:
    return [{"field": i.field, "message": i.message} for i in issues]
