"""Command bits: a rising edge becomes one controller command (pure).

The handshake, as a PLC function block's Execute input: the master writes the bit TRUE
(an edge from FALSE fires the command), the write's ADS answer is the controller's verdict
(0, or the error code below with the reason in GVL_Cmd.sLastCmdError), and the master writes
it FALSE again before the next edge. A refused edge leaves the bit FALSE: nothing moved.
Writing TRUE over TRUE fires nothing.

Refusals map to ADS codes: a bad test (the controller names a field under `spec.`) or bad
inputs -> INVALID_DATA (0x706); anything else the controller refuses (the sequencer, I/O
or runtime state, nothing loaded) -> INVALID_STATE (0x712); no controller -> NOT_READY
(0x707); no answer in time -> TIMEOUT (0x719).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from microvib.ads.core.ams import Err
from microvib.ads.core.symbols import SymbolTable
from microvib.ads.core.table import MAX_LINES
from microvib.proto import messages as m
from microvib.proto.testspec import TARGET_FIELDS, SpecError, TestSpec, parse_spec

PresetLoader = Callable[[str], list[TestSpec]]


class InputError(ValueError):
    """Inputs that make no command (answered INVALID_DATA, nothing sent)."""


def spec_from_fields(table: SymbolTable) -> TestSpec:
    """The test written as GVL_Cmd fields; InputError naming the bad one."""
    g = table.get
    n = int(g("GVL_Cmd.nLines"))  # type: ignore[call-overload]
    if not 1 <= n <= MAX_LINES:
        raise InputError(f"GVL_Cmd.nLines: {n}, allowed 1..{MAX_LINES}")
    freqs = g("GVL_Cmd.aFreq_Hz")
    targets = g("GVL_Cmd.aTarget")
    lines = [{"freq_hz": freqs[i],  # type: ignore[index]
              **{f: targets[i * 6 + j] for j, f in enumerate(TARGET_FIELDS)}}  # type: ignore[index]
             for i in range(n)]
    data: dict[str, Any] = {"name": g("GVL_Cmd.sName") or "ads-test", "lines": lines}
    for sym, key in (("fRamp_s", "ramp_s"), ("fSettle_s", "settle_s"),
                     ("fDwell_s", "dwell_s"), ("fAlarm_pct", "alarm_pct"),
                     ("fAbort_pct", "abort_pct")):
        value = float(g(f"GVL_Cmd.{sym}"))  # type: ignore[arg-type]
        if value != 0.0:
            data[key] = value
    try:
        return parse_spec(data)
    except SpecError as exc:
        raise InputError(f"GVL_Cmd test fields: {exc}") from None


def spec_for_load(table: SymbolTable, presets: PresetLoader) -> TestSpec:
    """The test bLoad sends: the preset named in sPreset (row nPresetRow), else the fields."""
    name = str(table.get("GVL_Cmd.sPreset")).strip()
    if not name:
        return spec_from_fields(table)
    try:
        rows = presets(name)
    except (SpecError, OSError) as exc:
        raise InputError(f"GVL_Cmd.sPreset {name!r}: {exc}") from None
    row = max(1, int(table.get("GVL_Cmd.nPresetRow")))  # type: ignore[call-overload]
    if row > len(rows):
        raise InputError(f"GVL_Cmd.nPresetRow {row}: {name} has {len(rows)} row(s)")
    return rows[row - 1]


def command_for(bit: str, table: SymbolTable, loaded: TestSpec | None,
                presets: PresetLoader) -> tuple[Any, TestSpec | None]:
    """(the Command a rising edge of `bit` sends, the spec it loads or None)."""
    match bit:
        case "bLoad":
            spec = spec_for_load(table, presets)
            return m.LoadTest(spec_json=spec.model_dump_json()), spec
        case "bIdentify":
            method = str(table.get("GVL_Cmd.sIdentMethod")).strip() or (
                loaded.identification.method if loaded is not None else "stepped")
            if method not in ("stepped", "multisine"):
                raise InputError(f"GVL_Cmd.sIdentMethod {method!r}: stepped or multisine")
            return m.Identify(method=method), None  # type: ignore[arg-type]
        case "bStart":
            n = int(table.get("GVL_Cmd.nIterations"))  # type: ignore[call-overload]
            if n > 20:
                raise InputError(f"GVL_Cmd.nIterations {n}: -1 (the test's) or 0..20")
            return m.Start(iterations=None if n < 0 else n), None
        case "bStop":
            return m.Stop(), None
        case "bAbort":
            return m.Abort(reason="ADS abort (GVL_Cmd.bAbort)"), None
        case "bReset":
            return m.Reset(), None
    raise InputError(f"{bit}: not a command bit")


def refusal_code(reply: m.CmdReply) -> int:
    """The ADS error of a controller refusal."""
    return Err.INVALID_DATA if reply.field.startswith("spec.") else Err.INVALID_STATE


def record(table: SymbolTable, bit: str, code: int, error: str, reply: m.CmdReply | None
           ) -> None:
    """The handshake's outputs after an edge was answered."""
    table.set("GVL_Cmd.sLastCmd", bit)
    table.set("GVL_Cmd.nLastCmdResult", int(code))
    table.set("GVL_Cmd.sLastCmdError", error)
    table.set("GVL_Cmd.nCmdCount", (int(table.get("GVL_Cmd.nCmdCount")) + 1) % 2**32)  # type: ignore[call-overload]
    uid = reply.data.get("run_uid") if reply is not None and reply.ok else None
    if isinstance(uid, str) and uid:
        table.set("GVL_Cmd.sRunUid", uid)
