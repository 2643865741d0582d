"""The UI's live view of a sweep: the profile so far, per pass, with its reference.

Fed the controller's run documents and results (proto.messages): a run whose start
document's spec is a sweep (proto.sweepspec) is followed; its ResultsMsg increments
("sweep live: ..." estimators) are appended to their pass, a pass's complete message
replaces what the increments gave. `frame()` is JSON-ready, operator units (mg,
mrad/s^2): per axis with a reference and per pass, at the measured points, the measured
amplitude and phase, the spec's reference with its alarm and abort bands, the notched
reference the controller held and which points are notched; per limit channel (leg
force, response channels: ResultsMsg.sweep) and pass, its value and its limit profile at
the points (N, mg or mrad/s^2) and their ratio.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from microvib.proto import messages as m
from microvib.proto.sweepspec import SweepSpec, parse_any
from microvib.proto.testspec import AXIS_SCALE, AXIS_UNIT, SpecError

LIVE = "sweep live: "


@dataclass
class _Pass:
    freq_hz: list[float] = field(default_factory=list)
    actual: list[list[float]] = field(default_factory=list)  # per point (6,) SI
    target: list[list[float]] = field(default_factory=list)
    phase_rad: list[list[float]] = field(default_factory=list)
    limit_value: list[list[float]] = field(default_factory=list)  # per point (L,) SI
    limit: list[list[float]] = field(default_factory=list)


@dataclass
class SweepLive:
    """The followed sweep run (run_uid "" when none)."""

    run_uid: str = ""
    test: str = ""
    spec: SweepSpec | None = None
    passes: dict[int, _Pass] = field(default_factory=dict)
    exit_status: str = ""
    limit_names: list[str] = field(default_factory=list)
    limit_units: list[str] = field(default_factory=list)

    def on_run_doc(self, doc: m.RunDoc) -> bool:
        """A run document; True when the view changed."""
        if doc.kind == "start":
            if str(doc.metadata.get("kind", "")) != "test":
                return False  # an identification between tests: keep the last sweep shown
            spec = None
            try:
                parsed = parse_any(doc.spec_json) if doc.spec_json else None
                spec = parsed if isinstance(parsed, SweepSpec) else None
            except (SpecError, ValueError):
                spec = None
            changed = spec is not None or self.spec is not None
            self.run_uid, self.test, self.spec = (doc.run_uid, doc.test_name, spec) \
                if spec is not None else ("", "", None)
            self.passes, self.exit_status = {}, ""
            n = spec.notching if spec is not None else None
            self.limit_names = n.limit_names() if n else []
            self.limit_units = n.limit_units() if n else []
            return changed
        if doc.run_uid == self.run_uid and self.spec is not None:
            self.exit_status = doc.exit_status
            return True
        return False

    def on_results(self, msg: m.ResultsMsg) -> bool:
        """A results message; True when it belonged to the followed sweep."""
        if self.spec is None or msg.run_uid != self.run_uid:
            return False
        p = self.passes.setdefault(msg.iteration, _Pass())
        if not msg.estimator.startswith(LIVE):
            p = self.passes[msg.iteration] = _Pass()  # the complete profile of the pass
        for i in range(0, len(msg.lines) - 5, 6):
            pt = msg.lines[i:i + 6]
            p.freq_hz.append(pt[0].freq_hz)
            p.actual.append([ln.actual for ln in pt])
            p.target.append([ln.target for ln in pt])
            p.phase_rad.append([ln.phase_rad for ln in pt])
        sw = msg.sweep
        if sw is not None and sw.limit_names == self.limit_names and self.limit_names:
            extra = sw.arrays()
            p.limit_value.extend(extra["limit_value"].tolist())
            p.limit.extend(extra["limit"].tolist())
        return True

    def frame(self) -> dict[str, Any] | None:
        """The view (module text), or None when no sweep is followed."""
        spec = self.spec
        if spec is None:
            return None
        axes = [{"axis": m.AXES[a], "unit": AXIS_UNIT[a],
                 "passes": [self._pass_json(n, p, a, spec) for n, p in
                            sorted(self.passes.items())]} for a in spec.axis_index()]
        return {"run_uid": self.run_uid, "test": self.test, "exit_status": self.exit_status,
                "start_hz": spec.start_hz, "end_hz": spec.end_hz,
                "alarm_db": spec.alarm_db, "abort_db": spec.abort_db,
                "passes": [{"pass": n, "from_hz": f0, "to_hz": f1}
                           for n, (f0, f1) in enumerate(spec.passes())], "axes": axes,
                "limits": self._limits_json()}

    def _limits_json(self) -> list[dict[str, Any]]:
        """Per limit channel, per pass: its value and limit at the points (operator
        units) and their ratio."""
        out = []
        for j, (name, unit) in enumerate(zip(self.limit_names, self.limit_units,
                                             strict=True)):
            k, op = (1.0, "N") if unit == "N" else (1e3, "mrad/s^2") \
                if unit == "rad/s^2" else (1.0 / AXIS_SCALE[0], "mg")
            passes = []
            for n, p in sorted(self.passes.items()):
                if len(p.limit) != len(p.freq_hz):  # a pass without them (older controller)
                    continue
                v = np.array([x[j] for x in p.limit_value]) * k
                lim = np.array([x[j] for x in p.limit]) * k
                passes.append({"pass": n, "freq_hz": list(p.freq_hz), "value": v.tolist(),
                               "limit": lim.tolist(),
                               "ratio": (v / np.maximum(lim, 1e-300)).tolist()})
            out.append({"name": name, "unit": op, "passes": passes})
        return out

    @staticmethod
    def _pass_json(n: int, p: _Pass, a: int, spec: SweepSpec) -> dict[str, Any]:
        """One pass of one axis at its points: measured amplitude and phase, the spec's
        reference, the notched one held, the bands around the reference (operator
        units), which points are notched."""
        k = 1.0 / AXIS_SCALE[a]
        f = np.asarray(p.freq_hz, float)
        target = np.asarray([t[a] for t in p.target], float) * k
        ref = np.abs(spec.reference_si(f)[:, a]) * k if f.size else np.zeros(0)

        def band(db: float) -> list[list[float]]:
            return [(ref * 10 ** (-db / 20)).tolist(), (ref * 10 ** (db / 20)).tolist()]

        return {"pass": n, "freq_hz": f.tolist(),
                "actual": [x[a] * k for x in p.actual], "target": target.tolist(),
                "reference": ref.tolist(), "alarm": band(spec.alarm_db),
                "abort": band(spec.abort_db),
                "phase_deg": [float(np.degrees(x[a])) for x in p.phase_rad],
                "notched": (target < ref * 10 ** (-0.1 / 20)).tolist()}
