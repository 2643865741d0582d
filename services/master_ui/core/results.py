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
from dataclasses import asdict, dataclass

from microvib.master_ui.core.units import to_operator, unit_of
from microvib.proto import messages as m

PASS = "pass"


@dataclass(frozen=True)
class Row:
    """One result row in operator units (mg or mrad/s^2, peak)."""

    test: str
    axis: str
    freq_hz: float
    target: float
    actual: float
    unit: str
    error_pct: float
    offaxis_pct: float
    status: str

    @property
    def passed(self) -> bool:
        return self.status == PASS


def rows_from_results(results: m.ResultsMsg) -> list[Row]:
    """The target rows of one test's results, in the order the controller sent them."""
    offaxis: dict[float, float] = {}
    for ln in results.lines:
        if ln.target == 0.0:
            key = round(ln.freq_hz, 6)
            offaxis[key] = max(offaxis.get(key, 0.0), abs(ln.offaxis_pct))
    rows = []
    for ln in results.lines:
        if ln.target == 0.0:
            continue
        rows.append(Row(
            test=results.test_name, axis=ln.axis, freq_hz=ln.freq_hz,
            target=to_operator(ln.axis, ln.target), actual=to_operator(ln.axis, ln.actual),
            unit=unit_of(ln.axis), error_pct=ln.error_pct,
            offaxis_pct=max(abs(ln.offaxis_pct), offaxis.get(round(ln.freq_hz, 6), 0.0)),
            status=ln.status))
    return rows


def all_within_bands(results: Iterable[m.ResultsMsg]) -> bool:
    """True when every line of every result (target and off-axis) has status 'pass'."""
    return all(ln.status == PASS for r in results for ln in r.lines)


def _fmt(value: float, unit: str) -> str:
    return f"{value:.2f}" if unit == "mg" or abs(value) < 100 else f"{value:.1f}"


def table_text(rows: Sequence[Row]) -> str:
    """The paper-style table: direction, frequency, target, actual, error %, off-axis, status."""
    head = ("test", "axis", "freq (Hz)", "target", "actual", "unit", "error (%)",
            "off-axis (%)", "status")
    body = [(r.test, r.axis, f"{r.freq_hz:g}", _fmt(r.target, r.unit), _fmt(r.actual, r.unit),
             r.unit, f"{r.error_pct:+.2f}", f"{r.offaxis_pct:.2f}",
             "PASS" if r.passed else r.status.upper()) for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) if body else len(h)
              for i, h in enumerate(head)]
    right = {2, 3, 4, 6, 7}

    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.rjust(w) if i in right else c.ljust(w)
                         for i, (c, w) in enumerate(zip(cells, widths, strict=True))).rstrip()

    out = [line(head), line(["-" * w for w in widths]), *(line(b) for b in body)]
    if rows:
        worst = max(rows, key=lambda r: abs(r.error_pct))
        out.append(f"max |error| {abs(worst.error_pct):.2f} % ({worst.axis}, "
                   f"{worst.freq_hz:g} Hz); {sum(r.passed for r in rows)}/{len(rows)} pass")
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


def run_json(summary: RunSummary, rows: Sequence[Row]) -> dict[str, object]:
    """The `--json` document: test, lines (operator units), iterations, identification, timing."""
    return {
        "test": summary.test,
        "lines": [{"axis": r.axis, "freq_hz": r.freq_hz, "target": r.target,
                   "actual": r.actual, "unit": r.unit, "error_pct": r.error_pct,
                   "offaxis_pct": r.offaxis_pct} for r in rows],
        "iterations": summary.iterations,
        "identification": {"method": summary.ident_method,
                           "emulated_s": summary.ident_emulated_s},
        "timing": {"emulated_s": summary.emulated_s, "wall_s": summary.wall_s},
    }


CSV_FIELDS = ("test", "axis", "freq_hz", "target", "actual", "unit", "error_pct",
              "offaxis_pct", "status")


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
