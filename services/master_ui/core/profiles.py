"""A test spec as a TOML profile (the format `proto.testspec.tests_from_toml` reads).

Written by hand (the standard library reads TOML but does not write it): the spec is flat
scalars, two tables and an array of line tables, so a small writer is exact. Fields at
their default are left out, so a profile says what is particular about the test.
"""

from __future__ import annotations

import json
import math
from typing import Any

from microvib.proto.testspec import IdentSpec, IterSpec, LineSpec, TestSpec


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


def spec_toml(spec: TestSpec) -> str:
    """The spec as TOML text; tests_from_toml(spec_toml(s)) == [s]."""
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
