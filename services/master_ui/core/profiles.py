"""A test spec as a TOML profile (the format `proto.testspec.tests_from_toml` reads).

Written by hand (the standard library reads TOML but does not write it): the spec is flat
scalars, two tables and an array of line tables, so a small writer is exact. Fields at
their default are left out, so a profile says what is particular about the test. A sweep
(SweepSpec) is written the same way: its profile an array of tables with the breakpoints
as inline tables, its notching a table (`sweep_toml`).
"""

from __future__ import annotations

import json
import math
from typing import Any

from microvib.proto.sweepspec import AnySpec, Breakpoint, SweepSpec
from microvib.proto.testspec import IdentSpec, IterSpec, LineSpec


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"{v} has no TOML form in a test spec")
        return repr(v)
    return json.dumps(str(v))  # a JSON string is a valid TOML basic string


def _changed(model: Any, default: Any) -> dict[str, Any]:
    return {k: v for k, v in model.model_dump().items() if v != getattr(default, k)}


def spec_toml(spec: AnySpec) -> str:
    """The spec as TOML text; tests_from_toml(spec_toml(s)) == [s] (a sweep: its parse
    with proto.sweepspec.parse_any)."""
    if isinstance(spec, SweepSpec):
        return sweep_toml(spec)
    out = [f"# microvib test profile: {spec.name}"]
    top = spec.model_dump(exclude={"identification", "iteration", "lines"})
    for key, v in top.items():
        if v is None or (key == "description" and not v):
            continue
        out.append(f"{key} = {_value(v)}")
    for table, model, default in (("identification", spec.identification, IdentSpec()),
                                  ("iteration", spec.iteration, IterSpec())):
        fields = _changed(model, default)
        if fields:
            out += ["", f"[{table}]", *(f"{k} = {_value(v)}" for k, v in fields.items())]
    for line in spec.lines:
        fields = {k: v for k, v in line.model_dump().items()
                  if k == "freq_hz" or v != LineSpec.model_fields[k].default}
        out += ["", "[[lines]]", *(f"{k} = {_value(v)}" for k, v in fields.items())]
    return "\n".join(out) + "\n"


def _points(points: list[Breakpoint]) -> str:
    return "[" + ", ".join(f"{{ freq_hz = {_value(p.freq_hz)}, amp = {_value(p.amp)} }}"
                           for p in points) + "]"


def sweep_toml(spec: SweepSpec) -> str:
    """A SweepSpec as TOML text (fields at their default left out, `mode` always)."""
    out = [f"# microvib sweep profile: {spec.name}", 'mode = "sweep"']
    skip = {"mode", "identification", "notching", "profile"}
    for key, field in SweepSpec.model_fields.items():
        v = getattr(spec, key)
        if key not in skip and v is not None and (field.is_required() or v != field.default):
            out.append(f"{key} = {_value(v)}")
    ident = _changed(spec.identification, IdentSpec(method="multisine"))
    if ident:  # the method too: the table's own default is "stepped", refused in a sweep
        ident = {"method": spec.identification.method, **ident}
        out += ["", "[identification]", *(f"{k} = {_value(v)}" for k, v in ident.items())]
    for p in spec.profile:
        out += ["", "[[profile]]", f"axis = {_value(p.axis)}",
                f"breakpoints = {_points(p.breakpoints)}"]
        out += [f"interpolation = {_value(p.interpolation)}"] * (p.interpolation != "loglog")
        out += [f"phase_deg = {_value(p.phase_deg)}"] * (p.phase_deg != 0.0)
    n = spec.notching
    if n is not None:
        out += ["", "[notching]"] + [f"leg_force_n = {_points(n.leg_force_n)}"] * bool(
            n.leg_force_n)
        for r in n.response:
            out += ["", "[[notching.response]]", f"channel = {_value(r.channel)}",
                    f"limit = {_points(r.limit)}"]
    return "\n".join(out) + "\n"
