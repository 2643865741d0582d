"""Run the paper's Table 5 test through ADS alone, as a TwinCAT master program would.

    .venv/bin/microvib lab --pace fast            # in another terminal (ADS on 127.0.0.1:48898)
    .venv/bin/python examples/ads_paper_table5.py [--host H] [--net-id N]

Only pyads (Beckhoff's ADS library) talks to the emulated PLC (AMS Net ID 127.0.0.1.1.1,
port 851): it selects the preset, raises the command bits (GVL_Cmd.bLoad, bIdentify,
bStart: a rising edge each, answered with the controller's verdict), follows the
sequencer by device notification, reads the results arrays and prints the table (operator
units: mg, mrad/s^2; full precision). Exit code as `microvib run`: 0 when every line
passes (or is "uncertain"), 1 when a line is out of its band, 3 when the run did not end.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

import pyads

AXES = ("x", "y", "z", "rx", "ry", "rz")
SCALE = (9.80665e-3,) * 3 + (1e-3,) * 3  # operator unit in SI: 1 mg, 1 mrad/s^2
UNIT = ("mg",) * 3 + ("mrad/s^2",) * 3
SEQ = ("IDLE", "IDENTIFYING", "READY", "RAMP_UP", "RUNNING", "JOGGING", "RAMP_DOWN", "DONE",
       "ABORTED", "FAULT")
LINES_AXES = pyads.PLCTYPE_LREAL * (16 * 6)
STATUS = ("pass", "uncertain", "alarm", "abort")


class Sequencer:
    """GVL_State.nSequencer by device notification (on change)."""

    def __init__(self, plc: pyads.Connection) -> None:
        self.cond = threading.Condition()
        self.state = ""
        self.seen: list[str] = []
        attr = pyads.NotificationAttrib(2, trans_mode=pyads.ADSTRANS_SERVERONCHA)

        @plc.notification(pyads.PLCTYPE_INT)
        def on_change(handle: int, name: str, timestamp: object, value: int) -> None:
            with self.cond:
                self.state = SEQ[value] if 0 <= value < len(SEQ) else "?"
                self.seen.append(self.state)
                self.cond.notify_all()

        self.handles = plc.add_device_notification("GVL_State.nSequencer", attr, on_change)

    def wait(self, states: set[str], after: int, timeout_s: float) -> str:
        """The first state in `states` notified after the first `after` notifications."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while True:
                hit = next((s for s in self.seen[after:] if s in states), None)
                if hit is not None:
                    return hit
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"sequencer never reached {sorted(states)}")
                self.cond.wait(left)


def edge(plc: pyads.Connection, bit: str) -> None:
    """A command: rising edge (answered with the controller's verdict), then re-arm."""
    try:
        plc.write_by_name(f"GVL_Cmd.{bit}", True, pyads.PLCTYPE_BOOL)
    except pyads.ADSError as exc:
        why = plc.read_by_name("GVL_Cmd.sLastCmdError", pyads.PLCTYPE_STRING)
        raise RuntimeError(f"{bit} refused ({exc}): {why}") from None
    plc.write_by_name(f"GVL_Cmd.{bit}", False, pyads.PLCTYPE_BOOL)


def wait_ready(plc: pyads.Connection, timeout_s: float = 60.0) -> None:
    """Runtime RUN (ADS ReadState) and I/O OP: the plant answers, feedback flows."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ads_state, _ = plc.read_state()
        io = plc.read_by_name("GVL_State.sIo", pyads.PLCTYPE_STRING)
        if ads_state == pyads.ADSSTATE_RUN and io == "OP":
            return
        time.sleep(0.2)
    raise TimeoutError("the PLC is not in RUN with its I/O in OP")


def read_results(plc: pyads.Connection) -> dict[str, object]:
    names = ["GVL_Result.nLines", "GVL_Result.sStatus", "GVL_Result.sTest",
             "GVL_Result.sRunUid", "GVL_Result.bFinal"]
    head = plc.read_list_by_name(names)  # one sum read
    arrays = {n: plc.read_by_name(f"GVL_Result.{n}", LINES_AXES)
              for n in ("aTarget", "aActual", "aError_pct", "aUncertainty")}
    arrays["aStatus"] = plc.read_by_name("GVL_Result.aStatus", pyads.PLCTYPE_INT * 96)
    freqs = plc.read_by_name("GVL_Result.aFreq_Hz", pyads.PLCTYPE_LREAL * 16)
    return {**{k.split(".")[1]: v for k, v in head.items()}, **arrays, "aFreq_Hz": freqs}


def table(res: dict[str, object]) -> tuple[list[str], bool]:
    """Text lines of the table (target axes only, as `microvib run`) and whether all pass."""
    rows = [f"{'axis':4} {'freq (Hz)':>9} {'target':>8} {'actual':>22} {'unit':8} "
            f"{'error (%)':>22} status"]
    ok = True
    for i in range(int(res["nLines"])):  # type: ignore[call-overload]
        for j, axis in enumerate(AXES):
            target = res["aTarget"][i * 6 + j]  # type: ignore[index]
            if target == 0.0:
                continue
            actual = res["aActual"][i * 6 + j] / SCALE[j]  # type: ignore[index]
            status = STATUS[res["aStatus"][i * 6 + j]]  # type: ignore[index]
            ok &= status in ("pass", "uncertain")
            rows.append(f"{axis:4} {res['aFreq_Hz'][i]:>9g} {target / SCALE[j]:>8.4g} "  # type: ignore[index]
                        f"{actual!r:>22} {UNIT[j]:8} "
                        f"{res['aError_pct'][i * 6 + j]!r:>22} {status.upper()}")  # type: ignore[index]
    return rows, ok


def run(plc: pyads.Connection, timeout_s: float) -> int:
    wait_ready(plc)
    seq = Sequencer(plc)
    try:
        if plc.read_by_name("GVL_State.sSequencer", pyads.PLCTYPE_STRING) in ("ABORTED",
                                                                             "FAULT"):
            edge(plc, "bReset")
        plc.write_by_name("GVL_Cmd.sPreset", "paper-table5", pyads.PLCTYPE_STRING)
        plc.write_by_name("GVL_Cmd.nPresetRow", 1, pyads.PLCTYPE_UINT)
        edge(plc, "bLoad")
        print(f"loaded {plc.read_by_name('GVL_Test.sName', pyads.PLCTYPE_STRING)} "
              f"({plc.read_by_name('GVL_Test.nLines', pyads.PLCTYPE_UINT)} lines)")
        mark = len(seq.seen)
        edge(plc, "bIdentify")
        end = seq.wait({"READY", "IDLE", "ABORTED", "FAULT"}, mark, timeout_s)
        if end != "READY":
            print(f"identification ended {end}", file=sys.stderr)
            return 3
        count = plc.read_by_name("GVL_Result.nCount", pyads.PLCTYPE_UDINT)
        mark = len(seq.seen)
        edge(plc, "bStart")
        uid = plc.read_by_name("GVL_Cmd.sRunUid", pyads.PLCTYPE_STRING)
        end = seq.wait({"DONE", "ABORTED", "FAULT"}, mark, timeout_s)
        if end != "DONE":
            print(f"run ended {end}", file=sys.stderr)
            return 3
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:  # the results travel beside the state
            res = read_results(plc)
            if res["sRunUid"] == uid and res["bFinal"] and \
                    plc.read_by_name("GVL_Result.nCount", pyads.PLCTYPE_UDINT) != count:
                break
            time.sleep(0.05)
        else:
            print("no final results", file=sys.stderr)
            return 3
    finally:
        plc.del_device_notification(*seq.handles)
    rows, ok = table(res)
    print(f"{res['sTest']} run {uid}: {res['sStatus']}")
    print("\n".join(rows))
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--host", default="127.0.0.1", help="the ADS server's address")
    p.add_argument("--net-id", default="127.0.0.1.1.1", help="the PLC's AMS Net ID")
    p.add_argument("--timeout", type=float, default=600.0, help="per phase, s (wall)")
    args = p.parse_args(argv)
    plc = pyads.Connection(args.net_id, pyads.PORT_TC3PLC1, args.host)
    try:
        plc.open()
        return run(plc, args.timeout)
    except (pyads.ADSError, RuntimeError, TimeoutError) as exc:
        print(f"ads_paper_table5: {exc}", file=sys.stderr)
        return 3
    finally:
        plc.close()


if __name__ == "__main__":
    sys.exit(main())
