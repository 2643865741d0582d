"""Whole-lab benchmarks: router + four processes over loopback.

- pipeline_rtf_b50 / pipeline_rtf_b250: emulated seconds per wall second in `fast` pacing
  with pass-through physics (the transport and the services' per-block work, not the
  dynamics), start-up excluded: a Jog of a few emulated seconds timed from the command's
  reply to the controller's return to idle.
- realtime_*: a realtime run (B = 5, a 1 ms task) of 60 emulated seconds with the
  nonlinear plant; lateness percentiles over every block, overruns per block, the slips
  (host stalls over 20 ms after which the deadlines moved on) and whether the jog ran to
  its end (1) or was aborted (0).
- host_stall_*: the same host running a bare spin loop, for comparison.
"""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path

from microvib.master_ui.shell.lab import Lab, LabOptions
from microvib.proto import messages as m
from microvib.proto.codec import Codec
from microvib.proto.states import ACTIVE, Io, Seq
from microvib.proto.transport import LatestValue, send_command


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _jog_and_time(lab: Lab, duration_s: float,
                  timeout_s: float) -> tuple[float, m.ControllerStatus]:
    """Run a Jog; returns (emulated s / wall s, last status)."""
    assert lab.link is not None
    status = LatestValue()
    done = threading.Event()

    def on_status(st: m.ControllerStatus) -> None:
        status.set(st)
        if st.sequencer_state not in ACTIVE:
            done.set()

    sub = lab.link.subscribe(lab.link.keys.controller_status, Codec(m.ControllerStatus),
                             on_status)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # the I/O comes up to OP once blocks flow
        st = status.get()
        if st is not None and st.io_state == Io.OP:
            break
        time.sleep(0.05)
    time.sleep(1.0)  # let start-up transients (first blocks, JIT caches) pass
    reply = send_command(lab.link, m.Jog(leg=1, freq_hz=20.0, amplitude_n=1.0,
                                         duration_s=duration_s))
    if not reply.ok:
        raise RuntimeError(f"jog refused: {reply.error}")
    t0 = time.perf_counter()
    k_start = int(reply.data.get("k", 0))
    time.sleep(0.3)
    done.clear()
    done.wait(timeout_s)
    wall = time.perf_counter() - t0
    st = status.get()
    sub.undeclare()
    return (st.k - k_start) / m.TICK_RATE_HZ / wall, st


def pipeline_rtf(block_ticks: int, duration_s: float) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        opts = LabOptions(port=_free_port(), rig_key=f"bench{block_ticks}", pace="fast",
                          plant_model="passthrough", ui_port=_free_port(),
                          log_dir=Path(tmp) / "logs", recordings_dir=str(Path(tmp) / "runs"),
                          extra_env={"MICROVIB_CONTROLLER_BLOCK_TICKS": str(block_ticks)})
        with Lab(opts) as lab:
            rtf, _ = _jog_and_time(lab, duration_s, timeout_s=600)
    return rtf


def realtime_lateness(duration_s: float) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        opts = LabOptions(port=_free_port(), rig_key="benchrt", pace="realtime",
                          ui_port=_free_port(), log_dir=Path(tmp) / "logs",
                          recordings_dir=str(Path(tmp) / "runs"),
                          extra_env={"MICROVIB_CONTROLLER_STATS_WINDOW_BLOCKS": "200000"})
        with Lab(opts) as lab:
            _, st = _jog_and_time(lab, duration_s, timeout_s=duration_s * 3 + 30)
    task = st.task
    return {
        "realtime_lateness_p50_us": task.lateness_p50_us,
        "realtime_lateness_p99_us": task.lateness_p99_us,
        "realtime_lateness_max_us": task.lateness_max_us,
        "realtime_overrun_fraction": task.exceed_count / max(task.cycle_count, 1),
        "realtime_slip_count": float(task.slip_count),
        "realtime_slipped_s": task.slipped_ms / 1e3,
        "realtime_completed": float(st.sequencer_state == Seq.IDLE),  # 0: the jog aborted
    }


def host_stalls(duration_s: float, slot_s: float = 1e-3, late_us: float = 100.0
                ) -> dict[str, float]:
    """What the host does to a bare spin loop (no Zenoh, no numpy): the longest time the
    loop did not run, and the fraction of 1 ms slots in which it lost the CPU for more
    than `late_us`. A realtime task cannot be more punctual than this."""
    slots_hit: set[int] = set()
    longest = 0.0
    t0 = last = time.perf_counter()
    end = t0 + duration_s
    while last < end:
        now = time.perf_counter()
        gap = now - last
        if gap > late_us * 1e-6:
            slots_hit.add(int((last - t0) / slot_s))
            longest = max(longest, gap)
        last = now
    return {"host_stall_max_us": longest * 1e6,
            "host_stall_slot_fraction": len(slots_hit) / (duration_s / slot_s)}


def run_bench(quick: bool = False) -> dict[str, float]:
    out = {
        "pipeline_rtf_b50": pipeline_rtf(50, 5.0 if quick else 20.0),
        "pipeline_rtf_b250": pipeline_rtf(250, 10.0 if quick else 60.0),
    }
    out.update(realtime_lateness(10.0 if quick else 60.0))
    out.update(host_stalls(2.0 if quick else 10.0))
    return out
