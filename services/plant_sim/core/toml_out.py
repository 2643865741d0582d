"""A small TOML writer for rig descriptions (dicts of scalars, lists and nested tables).

Only what `Rig.model_dump(mode="json")` produces: str, bool, int, float, lists of those or of
lists, nested dicts (tables) and lists of dicts (arrays of tables). No dependency needed.
"""

from __future__ import annotations

import json
import math
from typing import Any


def _scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _is_table_list(v: Any) -> bool:
    return isinstance(v, list | tuple) and bool(v) and all(isinstance(x, dict) for x in v)


def _emit(table: dict[str, Any], path: list[str], out: list[str]) -> None:
    plain = {k: v for k, v in table.items()
             if not isinstance(v, dict) and not _is_table_list(v)}
    for k, v in plain.items():
        out.append(f"{k} = {_scalar(v)}")
    for k, v in table.items():
        if isinstance(v, dict):
            out.append("")
            out.append(f"[{'.'.join([*path, k])}]")
            _emit(v, [*path, k], out)
        elif _is_table_list(v):
            for item in v:
                out.append("")
                out.append(f"[[{'.'.join([*path, k])}]]")
                _emit(item, [*path, k], out)


def dumps(data: dict[str, Any]) -> str:
    """`data` as TOML text."""
    out: list[str] = []
    _emit(data, [], out)
    return "\n".join(out).lstrip("\n") + "\n"
