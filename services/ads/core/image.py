"""What the controller publishes, written into the symbol table (pure).

One function per message type; each sets the symbols of one GVL from one message, so a
symbol always shows one message's values (never half of two).
"""

from __future__ import annotations

import numpy as np

from microvib.ads.core.ams import AdsState
from microvib.ads.core.symbols import SymbolTable
from microvib.ads.core.table import LINE_STATUS_CODES, MAX_FRF_FREQS, MAX_LINES, SEQ_STATES
from microvib.proto import messages as m
from microvib.proto.states import Runtime, Seq
from microvib.proto.testspec import TestSpec

ADS_STATE = {Runtime.RUN: AdsState.RUN, Runtime.STOP: AdsState.STOP,
             Runtime.CONFIG: AdsState.CONFIG}


def apply_status(table: SymbolTable, st: m.ControllerStatus) -> None:
    s = table.set
    s("GVL_State.sRuntime", st.runtime_state)
    s("GVL_State.nAdsState", int(ADS_STATE.get(st.runtime_state, AdsState.INVALID)))
    s("GVL_State.sIo", st.io_state)
    s("GVL_State.sSequencer", st.sequencer_state)
    seq = st.sequencer_state
    s("GVL_State.nSequencer", SEQ_STATES.index(seq) if seq in SEQ_STATES else -1)
    s("GVL_State.sPhase", st.phase)
    s("GVL_State.fProgress", float(st.progress))
    s("GVL_State.sPace", st.pace)
    s("GVL_State.nTick", int(st.k))
    s("GVL_State.fEmulatedTime_s", st.k * m.TICK_S)
    s("GVL_State.bFault", seq == Seq.FAULT)
    s("GVL_State.sFaultCause", st.fault_cause)
    s("GVL_State.bControllerAlive", True)
    s("GVL_State.nStatusCount", (int(table.get("GVL_State.nStatusCount")) + 1) % 2**32)
    s("GVL_Task.nCycleCount", st.task.cycle_count % 2**32)
    s("GVL_Task.fLastExecTime_us", float(st.task.last_exec_us))
    s("GVL_Task.fMaxExecTime_us", float(st.task.max_exec_us))
    s("GVL_Task.nExceedCount", st.task.exceed_count % 2**32)
    s("GVL_Task.nBlockTicks", int(st.block_ticks))


def controller_lost(table: SymbolTable) -> None:
    """No status for a while: the runtime is not reachable (ReadState answers STOP)."""
    table.set("GVL_State.bControllerAlive", False)
    table.set("GVL_State.nAdsState", int(AdsState.STOP))


def apply_event(table: SymbolTable, ev: m.Event) -> None:
    if ev.severity in ("warning", "error"):
        table.set("GVL_State.sAlarm", f"{ev.kind}: {ev.message}")
        table.set("GVL_State.nAlarmCount", (int(table.get("GVL_State.nAlarmCount")) + 1) % 2**32)


def apply_test(table: SymbolTable, spec: TestSpec) -> None:
    table.set("GVL_Test.sName", spec.name)
    table.set("GVL_Test.nLines", min(len(spec.lines), MAX_LINES))
    table.set("GVL_Test.aFreq_Hz", [ln.freq_hz for ln in spec.lines])
    table.set("GVL_Test.aTarget",
              [v for ln in spec.lines[:MAX_LINES] for v in ln.targets_operator()])


def _grid(lines: list[m.LineResult], freqs: list[float], field: str, fill: float = 0.0
          ) -> list[float]:
    """(MAX_LINES, 6) row-major of one field of the per-axis results."""
    out = np.full((MAX_LINES, 6), fill)
    for r in lines:
        if r.freq_hz in freqs and r.axis in m.AXES:
            i = freqs.index(r.freq_hz)
            if i < MAX_LINES:
                value = LINE_STATUS_CODES.get(r.status, -1) if field == "status" \
                    else getattr(r, field)
                out[i, m.AXES.index(r.axis)] = value
    return out.ravel().tolist()


def apply_results(table: SymbolTable, res: m.ResultsMsg) -> None:
    freqs: list[float] = []
    for r in res.lines:
        if r.freq_hz not in freqs:
            freqs.append(r.freq_hz)
    s = table.set
    s("GVL_Result.bFinal", res.final)
    s("GVL_Result.sRunUid", res.run_uid)
    s("GVL_Result.sTest", res.test_name)
    s("GVL_Result.sStatus", res.status)
    s("GVL_Result.nStatus", LINE_STATUS_CODES.get(res.status, -1))
    s("GVL_Result.nIteration", res.iteration)
    s("GVL_Result.nLines", min(len(freqs), MAX_LINES))
    s("GVL_Result.fEmulated_s", float(res.emulated_s))
    s("GVL_Result.aFreq_Hz", freqs)
    for sym, field in (("aTarget", "target"), ("aActual", "actual"), ("aPhase_rad", "phase_rad"),
                       ("aError_pct", "error_pct"), ("aOffAxis_pct", "offaxis_pct"),
                       ("aUncertainty", "uncertainty")):
        s(f"GVL_Result.{sym}", _grid(res.lines, freqs, field))
    s("GVL_Result.aStatus", [int(v) for v in _grid(res.lines, freqs, "status", -1)])
    # last: a client that waits for nCount to grow then reads a complete result
    s("GVL_Result.nCount", (int(table.get("GVL_Result.nCount")) + 1) % 2**32)


def apply_frf(table: SymbolTable, frf: m.FrfMsg) -> None:
    n = min(len(frf.freqs_hz), MAX_FRF_FREQS)
    h = frf.h_array()[:n]
    re, im, cond = h.real.ravel(), h.imag.ravel(), frf.cond_array()[:n]
    table.set("GVL_Frf.sMethod", frf.method)
    table.set("GVL_Frf.nFreqs", n)
    table.set("GVL_Frf.aFreq_Hz", frf.freqs_hz[:n])
    table.set("GVL_Frf.aRe", re.tolist())
    table.set("GVL_Frf.aIm", im.tolist())
    table.set("GVL_Frf.aCond", cond.tolist())
    table.set("GVL_Frf.nCount", (int(table.get("GVL_Frf.nCount")) + 1) % 2**32)


def apply_drive(table: SymbolTable, block: m.DriveBlock) -> None:
    force = block.force_n_array()
    if len(force):
        table.set("GVL_Io.aLegForce_N", force[-1].tolist())
    table.set("GVL_Io.nDriveBlocks", (int(table.get("GVL_Io.nDriveBlocks")) + 1) % 2**32)
