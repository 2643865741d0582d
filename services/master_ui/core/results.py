"""Results in the paper's form: rows in operator units, the text table, JSON and CSV.

A row is one axis at one line with a non-zero target (the paper's Tables 3-5); the
off-axis residual of a row is the largest residual the controller reported for an axis
with zero target at the same line. The JSON layout is the one `microvib run --json`
promises (issue 4, item 8).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

from microvib.master_ui.core.units import to_operator, unit_of
from microvib.proto import messages as m
from microvib.proto.testspec import MG_M_S2

PASS = "pass"
OUT_OF_BAND = ("alarm", "abort")
_RANK = {st: i for i, st in enumerate(m.LINE_STATUSES)}


def worst(statuses: Iterable[str]) -> str:
    """The most severe line status (pass < uncertain < alarm < abort); 'pass' if none."""
    return max(statuses, key=lambda st: _RANK.get(st, len(_RANK)), default=PASS)


@dataclass(frozen=True)
class Row:
    """One result row in operator units (mg or mrad/s^2, peak). uncertainty: standard
    uncertainty of `actual`, same unit; status: the controller's verdict for this axis and
    the off-axis residuals of its line (the worst of them)."""

    test: str
    axis: str
    freq_hz: float
    target: float
    actual: float
    unit: str
    error_pct: float
    offaxis_pct: float
    status: str
    uncertainty: float = 0.0
    window_s: float = 0.0

    @property
    def passed(self) -> bool:
        return self.status == PASS


def rows_from_results(results: m.ResultsMsg) -> list[Row]:
    """The target rows of one test's results, in the order the controller sent them."""
    offaxis: dict[float, float] = {}
    off_status: dict[float, list[str]] = {}
    for ln in results.lines:
        if ln.target == 0.0:
            key = round(ln.freq_hz, 6)
            offaxis[key] = max(offaxis.get(key, 0.0), abs(ln.offaxis_pct))
            off_status.setdefault(key, []).append(ln.status)
    rows = []
    for ln in results.lines:
        if ln.target == 0.0:
            continue
        key = round(ln.freq_hz, 6)
        rows.append(Row(
            test=results.test_name, axis=ln.axis, freq_hz=ln.freq_hz,
            target=to_operator(ln.axis, ln.target), actual=to_operator(ln.axis, ln.actual),
            unit=unit_of(ln.axis), error_pct=ln.error_pct,
            offaxis_pct=max(abs(ln.offaxis_pct), offaxis.get(key, 0.0)),
            status=worst([ln.status, *off_status.get(key, [])]),
            uncertainty=to_operator(ln.axis, ln.uncertainty), window_s=ln.window_s))
    return rows


def all_within_bands(results: Iterable[m.ResultsMsg]) -> bool:
    """True when no line of any result (target or off-axis) is out of its bands."""
    return not any(ln.status in OUT_OF_BAND for r in results for ln in r.lines)


def run_status(results: Sequence[m.ResultsMsg], ended: Sequence[str]) -> str:
    """The verdict of a run of one or more tests: the worst line status of their final
    results ("pass", "uncertain", "alarm", "abort"), or, when a test did not complete,
    how it ended ("aborted", "fault", "refused", "interrupted", ...; `ended` holds the
    end state of each test that did not complete, lower case)."""
    if ended:
        return ended[0]
    return worst(ln.status for r in results for ln in r.lines)


EXIT_CODES = {"pass": 0, "uncertain": 0, "alarm": 1, "abort": 1}


def exit_code(status: str) -> int:
    """0 every line passed (or is uncertain: inside its band within the noise, reported),
    1 a line out of its alarm or abort band, 3 refused, aborted, faulted or interrupted."""
    return EXIT_CODES.get(status, 3)


UNIT_SYSTEMS: dict[str, dict[str, tuple[str, float]]] = {
    "operator": {"mg": ("mg", 1.0), "mrad/s^2": ("mrad/s^2", 1.0)},
    "si": {"mg": ("m/s^2", MG_M_S2), "mrad/s^2": ("rad/s^2", 1e-3)},
    "g": {"mg": ("g", 1e-3), "mrad/s^2": ("rad/s^2", 1e-3)},
}
"""Unit systems of the result rows: operator unit -> (shown unit, factor), per kind."""


def in_units(rows: Sequence[Row], system: str) -> list[Row]:
    """The rows in a unit system of UNIT_SYSTEMS (errors in % do not change); ValueError
    naming the systems when unknown."""
    try:
        table = UNIT_SYSTEMS[system]
    except KeyError:
        raise ValueError(f"units {system!r}: one of {', '.join(UNIT_SYSTEMS)}") from None
    out = []
    for r in rows:
        unit, k = table.get(r.unit, (r.unit, 1.0))
        out.append(replace(r, unit=unit, target=r.target * k, actual=r.actual * k,
                           uncertainty=r.uncertainty * k))
    return out


def fmt_value(value: float, unit: str) -> str:
    """A result value as the tables print it (2 decimals in mg, 4 significant in SI)."""
    return _fmt(value, unit)


def _fmt(value: float, unit: str) -> str:
    if unit not in ("mg", "mrad/s^2"):
        return f"{value:.4g}"  # SI and g values are small: significant digits
    return f"{value:.2f}" if unit == "mg" or abs(value) < 100 else f"{value:.1f}"


def table_text(rows: Sequence[Row]) -> str:
    """The paper-style table: direction, frequency, target, actual, error %, off-axis, status."""
    head = ("test", "axis", "freq (Hz)", "target", "actual", "unit", "error (%)",
            "off-axis (%)", "status")
    body = [(r.test, r.axis, f"{r.freq_hz:g}", _fmt(r.target, r.unit), _fmt(r.actual, r.unit),
             r.unit, f"{r.error_pct:+.2f}", f"{r.offaxis_pct:.2f}",
             r.status.upper()) for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h)
              for i, h in enumerate(head)]
    right = {2, 3, 4, 6, 7}

    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.rjust(w) if i in right else c.ljust(w)
                         for i, (c, w) in enumerate(zip(cells, widths, strict=True))).rstrip()

    out = [line(head), line(["-" * w for w in widths]), *(line(b) for b in body)]
    if rows:
        big = max(rows, key=lambda r: abs(r.error_pct))
        counts = ", ".join(f"{sum(r.status == st for r in rows)} {st}"
                           for st in m.LINE_STATUSES[1:] if any(r.status == st for r in rows))
        out.append(f"max |error| {abs(big.error_pct):.2f} % ({big.axis}, "
                   f"{big.freq_hz:g} Hz); {sum(r.passed for r in rows)}/{len(rows)} pass"
                   + (f", {counts}" if counts else ""))
    return "\n".join(out)


@dataclass(frozen=True)
class RunSummary:
    """What `microvib run` reports beside the rows. Times in seconds."""

    test: str
    iterations: int
    ident_method: str
    ident_emulated_s: float
    emulated_s: float
    wall_s: float


def run_json(summary: RunSummary, rows: Sequence[Row], status: str = ""
             ) -> dict[str, object]:
    """The `--json` document: test, run status, lines (operator units, each with its
    status and standard uncertainty), iterations, identification, timing."""
    return {
        "test": summary.test,
        "status": status or worst(r.status for r in rows),
        "lines": [{"axis": r.axis, "freq_hz": r.freq_hz, "target": r.target,
                   "actual": r.actual, "unit": r.unit, "error_pct": r.error_pct,
                   "offaxis_pct": r.offaxis_pct, "status": r.status,
                   "uncertainty": r.uncertainty, "window_s": r.window_s} for r in rows],
        "iterations": summary.iterations,
        "identification": {"method": summary.ident_method,
                           "emulated_s": summary.ident_emulated_s},
        "timing": {"emulated_s": summary.emulated_s, "wall_s": summary.wall_s},
    }


CSV_FIELDS = ("test", "axis", "freq_hz", "target", "actual", "unit", "error_pct",
              "offaxis_pct", "status", "uncertainty", "window_s")


def csv_text(rows: Sequence[Row]) -> str:
    """The rows as CSV with a header (operator units)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow(asdict(r))
    return buf.getvalue()


def row_dicts(rows: Sequence[Row]) -> list[dict[str, object]]:
    """Rows as dicts (for the web page), with `passed` added."""
    return [{**asdict(r), "passed": r.passed} for r in rows]


def live_errors(targets: Sequence[dict[str, Any]], lines: Sequence[dict[str, Any]],
                rel_hz: float = 1e-6
                ) -> list[dict[str, object]]:
    """Per test line and axis with a target, the live magnitude error (%) of the DAQ's
    line estimate against it (None where the DAQ has no estimate of that line yet).

    targets: [{"freq_hz", "target": 6 values}]; lines: [{"freq_hz", "amplitude": 6
    values}], both in operator units (mg, mrad/s^2)."""
    out: list[dict[str, object]] = []
    for t in targets:
        f = float(t["freq_hz"])
        est = next((ln for ln in lines
                    if abs(float(ln["freq_hz"]) - f) <= rel_hz * max(f, 1.0)), None)
        for axis, target in zip(m.AXES, t["target"], strict=True):
            if not target:
                continue
            actual = float(est["amplitude"][m.AXES.index(axis)]) if est else None
            err = None if actual is None else 100.0 * (actual - target) / target
            out.append({"freq_hz": f, "axis": axis, "target": float(target),
                        "actual": actual, "error_pct": err})
    return out
