"""The emulated PLC's symbol table (documented, with types, in services/controller/ADS.md).

Global variable lists as a TwinCAT project would have them: GVL_State (runtime, I/O and
sequencer state, alarm and fault text), GVL_Task (task statistics), GVL_Test (the loaded
test), GVL_Cmd (inputs and the command bits with their handshake), GVL_Result (the last
results, per line and axis), GVL_Frf (the identified FRF) and GVL_Io (leg forces).
Arrays of lines hold MAX_LINES rows, axes in the order x, y, z, rx, ry, rz.
"""

from __future__ import annotations

from microvib.ads.core.symbols import SymbolDef, SymbolTable, t
from microvib.proto.states import Seq

MAX_LINES = 16
MAX_FRF_FREQS = 256
COMMANDS = ("bLoad", "bIdentify", "bStart", "bStop", "bAbort", "bReset")
# nSequencer codes (ADS.md): fixed, whatever order the enum has
SEQ_STATES = (Seq.IDLE, Seq.IDENTIFYING, Seq.READY, Seq.RAMP_UP, Seq.RUNNING, Seq.JOGGING,
              Seq.RAMP_DOWN, Seq.DONE, Seq.ABORTED, Seq.FAULT)
LINE_STATUS_CODES = {"pass": 0, "uncertain": 1, "alarm": 2, "abort": 3}

S15, S31, S63, S255 = (t("STRING", strlen=n) for n in (15, 31, 63, 255))
LINES = t("LREAL", MAX_LINES)
LINES_AXES = t("LREAL", MAX_LINES, 6)


def _ro(name: str, ty: object, comment: str) -> SymbolDef:
    return SymbolDef(name, ty, False, comment)  # type: ignore[arg-type]


def _rw(name: str, ty: object, comment: str) -> SymbolDef:
    return SymbolDef(name, ty, True, comment)  # type: ignore[arg-type]


STATE = [
    _ro("GVL_State.sRuntime", S15, "runtime state: CONFIG, RUN, STOP"),
    _ro("GVL_State.nAdsState", t("UINT"), "the runtime as ADS state: 15 CONFIG, 5 RUN, 6 STOP"),
    _ro("GVL_State.sIo", S15, "I/O state: INIT, PREOP, SAFEOP, OP"),
    _ro("GVL_State.sSequencer", S15, "sequencer state (IDLE ... FAULT)"),
    _ro("GVL_State.nSequencer", t("INT"), "sequencer state as its index in SEQ_STATES"),
    _ro("GVL_State.sPhase", S31, "phase of the active plan"),
    _ro("GVL_State.fProgress", t("LREAL"), "progress of the active plan, 0..1"),
    _ro("GVL_State.sPace", S15, "pacing: fast, realtime, step"),
    _ro("GVL_State.nTick", t("LINT"), "emulated tick k (5 kHz)"),
    _ro("GVL_State.fEmulatedTime_s", t("LREAL"), "emulated time k / 5000, s"),
    _ro("GVL_State.bFault", t("BOOL"), "TRUE while the sequencer is in FAULT"),
    _ro("GVL_State.sFaultCause", S255, "why the PLC faulted"),
    _ro("GVL_State.sAlarm", S255, "the last warning or error event of the controller"),
    _ro("GVL_State.nAlarmCount", t("UDINT"), "warning and error events so far"),
    _ro("GVL_State.bControllerAlive", t("BOOL"), "a controller status arrived within 2 s"),
    _ro("GVL_State.nStatusCount", t("UDINT"), "controller status messages received"),
]
TASK = [
    _ro("GVL_Task.nCycleCount", t("UDINT"), "task cycles (blocks) run"),
    _ro("GVL_Task.fLastExecTime_us", t("LREAL"), "execution time of the last cycle, us"),
    _ro("GVL_Task.fMaxExecTime_us", t("LREAL"), "largest execution time, us"),
    _ro("GVL_Task.nExceedCount", t("UDINT"), "cycles that overran their period"),
    _ro("GVL_Task.nBlockTicks", t("UDINT"), "ticks per task cycle (B)"),
]
TEST = [
    _ro("GVL_Test.sName", S63, "the loaded test's name"),
    _ro("GVL_Test.nLines", t("UINT"), "its number of lines"),
    _ro("GVL_Test.aFreq_Hz", LINES, "line frequencies, Hz"),
    _ro("GVL_Test.aTarget", LINES_AXES, "peak targets per line and axis, mg and mrad/s^2"),
]
CMD = [
    _rw("GVL_Cmd.sPreset", S63, "bLoad: a bundled preset (paper-table5); '' = the fields"),
    _rw("GVL_Cmd.nPresetRow", t("UINT"), "bLoad: row of a multi-row preset, 1-based (0 = 1)"),
    _rw("GVL_Cmd.sName", S63, "bLoad from fields: test name"),
    _rw("GVL_Cmd.nLines", t("UINT"), "bLoad from fields: number of lines"),
    _rw("GVL_Cmd.aFreq_Hz", LINES, "bLoad from fields: line frequencies, Hz"),
    _rw("GVL_Cmd.aTarget", LINES_AXES, "bLoad from fields: targets, mg and mrad/s^2"),
    _rw("GVL_Cmd.fRamp_s", t("LREAL"), "bLoad from fields: ramp, s (0 = default)"),
    _rw("GVL_Cmd.fSettle_s", t("LREAL"), "bLoad from fields: settle, s (0 = default)"),
    _rw("GVL_Cmd.fDwell_s", t("LREAL"), "bLoad from fields: dwell, s (0 = default)"),
    _rw("GVL_Cmd.fAlarm_pct", t("LREAL"), "bLoad from fields: alarm band, % (0 = default)"),
    _rw("GVL_Cmd.fAbort_pct", t("LREAL"), "bLoad from fields: abort band, % (0 = default)"),
    _rw("GVL_Cmd.sIdentMethod", S15, "bIdentify: stepped or multisine ('' = the test's)"),
    _rw("GVL_Cmd.nIterations", t("INT"), "bStart: eq. (15) iterations, -1 = the test's"),
    *(SymbolDef(f"GVL_Cmd.{c}", t("BOOL"), True, "command: rising edge", command=True)
      for c in COMMANDS),
    _ro("GVL_Cmd.sLastCmd", S15, "the last command bit that fired"),
    _ro("GVL_Cmd.nLastCmdResult", t("UDINT"), "its ADS result: 0 accepted, else the error"),
    _ro("GVL_Cmd.sLastCmdError", S255, "the controller's reason for a refusal"),
    _ro("GVL_Cmd.nCmdCount", t("UDINT"), "command bits that fired"),
    _ro("GVL_Cmd.sRunUid", S63, "run uid of the last Identify or Start"),
]
RESULT = [
    _ro("GVL_Result.nCount", t("UDINT"), "results received (a new one: it grows)"),
    _ro("GVL_Result.bFinal", t("BOOL"), "the last result is the run's final one"),
    _ro("GVL_Result.sRunUid", S63, "run uid of the last result"),
    _ro("GVL_Result.sTest", S63, "test name of the last result"),
    _ro("GVL_Result.sStatus", S15, "the run's status: pass, uncertain, alarm, abort"),
    _ro("GVL_Result.nStatus", t("INT"), "the same as 0..3"),
    _ro("GVL_Result.nIteration", t("INT"), "iteration of the result, from 0"),
    _ro("GVL_Result.nLines", t("UINT"), "lines in the result"),
    _ro("GVL_Result.fEmulated_s", t("LREAL"), "emulated duration of the run, s"),
    _ro("GVL_Result.aFreq_Hz", LINES, "line frequencies, Hz"),
    _ro("GVL_Result.aTarget", LINES_AXES, "target amplitude, SI (m/s^2, rad/s^2)"),
    _ro("GVL_Result.aActual", LINES_AXES, "measured amplitude, SI"),
    _ro("GVL_Result.aPhase_rad", LINES_AXES, "measured phase, rad"),
    _ro("GVL_Result.aError_pct", LINES_AXES, "error, % of target (signed)"),
    _ro("GVL_Result.aOffAxis_pct", LINES_AXES, "zero-target axis residual, %"),
    _ro("GVL_Result.aUncertainty", LINES_AXES, "standard uncertainty of aActual, SI"),
    _ro("GVL_Result.aStatus", t("INT", MAX_LINES, 6), "0 pass 1 uncertain 2 alarm 3 abort"),
]
FRF = [
    _ro("GVL_Frf.nCount", t("UDINT"), "FRFs received"),
    _ro("GVL_Frf.sMethod", S31, "identification method"),
    _ro("GVL_Frf.nFreqs", t("UINT"), "frequencies held (at most 256)"),
    _ro("GVL_Frf.aFreq_Hz", t("LREAL", MAX_FRF_FREQS), "frequencies, Hz"),
    _ro("GVL_Frf.aRe", t("LREAL", MAX_FRF_FREQS, 6, 6), "Re H[f, dof, leg], SI per N"),
    _ro("GVL_Frf.aIm", t("LREAL", MAX_FRF_FREQS, 6, 6), "Im H[f, dof, leg], SI per N"),
    _ro("GVL_Frf.aCond", t("LREAL", MAX_FRF_FREQS), "condition number per frequency"),
]
IO = [
    _ro("GVL_Io.aLegForce_N", t("LREAL", 6), "leg force commands of the last drive block, N"),
    _ro("GVL_Io.nDriveBlocks", t("UDINT"), "drive blocks seen since the first read of a leg"),
]


def build_table() -> SymbolTable:
    table = SymbolTable.build([*STATE, *TASK, *TEST, *CMD, *RESULT, *FRF, *IO])
    table.set("GVL_State.sRuntime", "CONFIG")
    table.set("GVL_State.nAdsState", 15)
    table.set("GVL_Cmd.nIterations", -1)
    table.set("GVL_Result.nStatus", -1)
    table.set("GVL_Result.aStatus", [-1] * MAX_LINES * 6)
    return table
