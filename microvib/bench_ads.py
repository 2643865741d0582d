"""The ADS server through pyads (the real Beckhoff library) against a private fast lab.

- ads_read_by_name_us: one `read_by_name` of a UDINT (handle by name, read by handle,
  release: three AMS round trips), mean wall time.
- ads_read_by_handle_us: one read by a handle kept open (one round trip).
- ads_sum_read_us: one sum read of 5 symbols (`read_list_by_name`, symbol info cached).
- ads_notification_rate_hz: on-change notifications of GVL_Task.nCycleCount per wall
  second while the controller jogs a leg (the controller's status runs at 20 Hz with ADS).

pyads connects to the fixed AMS/TCP port 48898: the suite needs it free (else it reports
nothing).
"""

from __future__ import annotations

import socket
import sys
import threading
import time

from microvib.bench_pipeline import _free_port
from microvib.master_ui.shell.lab import Lab, LabOptions
from microvib.proto import messages as m
from microvib.proto.transport import send_command

ADS_PORT = 48898


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) != 0


def _mean_us(fn: object, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()  # type: ignore[operator]
    return (time.perf_counter() - t0) / n * 1e6


def _wait_op(plc: object, timeout_s: float = 60.0) -> None:
    import pyads

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if plc.read_by_name("GVL_State.sIo", pyads.PLCTYPE_STRING) == "OP":  # type: ignore[attr-defined]
            return
        time.sleep(0.1)
    raise TimeoutError("the lab's I/O never reached OP")


def _notification_rate(lab: Lab, plc: object, jog_s: float) -> float:
    """On-change cycle-count notifications per wall second during a jog."""
    import pyads

    stamps: list[float] = []
    lock = threading.Lock()

    def on_note(notification: object, name: str) -> None:
        with lock:
            stamps.append(time.perf_counter())

    attr = pyads.NotificationAttrib(4, trans_mode=pyads.ADSTRANS_SERVERONCHA)
    handles = plc.add_device_notification("GVL_Task.nCycleCount", attr, on_note)  # type: ignore[attr-defined]
    try:
        assert lab.link is not None
        reply = send_command(lab.link, m.Jog(leg=1, freq_hz=20.0,
                                             amplitude_n=1.0, duration_s=jog_s))
        if not reply.ok:
            raise RuntimeError(f"jog refused: {reply.error}")
        t0 = time.perf_counter()
        time.sleep(0.2)
        deadline = t0 + 120
        while time.perf_counter() < deadline:
            seq = plc.read_by_name("GVL_State.sSequencer", pyads.PLCTYPE_STRING)  # type: ignore[attr-defined]
            if seq != "JOGGING":
                break
            time.sleep(0.05)
        t1 = time.perf_counter()
    finally:
        plc.del_device_notification(*handles)  # type: ignore[attr-defined]
    with lock:
        inside = [s for s in stamps if t0 <= s <= t1]
    return len(inside) / max(t1 - t0, 1e-9)


def run_bench(quick: bool) -> dict[str, float]:
    try:
        import pyads
    except ImportError:
        return {}
    if not _port_free(ADS_PORT):
        print(f"bench ads: port {ADS_PORT} in use (another lab?); skipped", file=sys.stderr)
        return {}
    n = 200 if quick else 2000
    opts = LabOptions(port=_free_port(), rig_key="benchads", pace="fast",
                      services=("plant", "daq", "controller", "ads"), ads_port=ADS_PORT)
    with Lab(opts) as lab:
        plc = pyads.Connection("127.0.0.1.1.1", pyads.PORT_TC3PLC1, "127.0.0.1")
        plc.open()
        try:
            _wait_op(plc)
            by_name = _mean_us(lambda: plc.read_by_name("GVL_Task.nCycleCount",
                                                        pyads.PLCTYPE_UDINT), n)
            handle = plc.get_handle("GVL_Task.nCycleCount")
            by_handle = _mean_us(lambda: plc.read_by_name("", pyads.PLCTYPE_UDINT,
                                                          handle=handle), n)
            plc.release_handle(handle)
            names = ["GVL_State.sSequencer", "GVL_State.nTick", "GVL_Task.nCycleCount",
                     "GVL_State.fProgress", "GVL_Result.nCount"]
            sum_read = _mean_us(lambda: plc.read_list_by_name(names), n // 2)
            rate = _notification_rate(lab, plc, 60.0 if quick else 300.0)
        finally:
            plc.close()
    return {"ads_read_by_name_us": by_name, "ads_read_by_handle_us": by_handle,
            "ads_sum_read_us": sum_read, "ads_notification_rate_hz": rate}
