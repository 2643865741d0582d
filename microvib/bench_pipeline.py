"""Whole-lab benchmarks: router + four processes over loopback.

- pipeline_rtf_b50 / pipeline_rtf_b250: emulated seconds per wall second in `fast` pacing
  with pass-through physics (the transport and the services' per-block work, not the
  dynamics), start-up excluded: a Jog of a few emulated seconds timed from the command's
  reply to the controller's return to idle; pipeline_cpu_us_per_block_b250_<process>: the
  CPU each lab process (router, plant, DAQ, controller, UI) spent per block over that jog;
  the same with suffix `_direct` for a lab whose block processes link to each other
  directly (`microvib lab --direct`: the block path skips the router's hop).
- realtime_*: a realtime run (the default B = 25, a 5 ms task) of 60 emulated seconds with
  the nonlinear plant; lateness percentiles over every block, overruns per block, the slips
  (host stalls over 20 ms after which the deadlines moved on) and whether the jog ran to
  its end (1) or was aborted (0); realtime_plant_* / realtime_daq_*: the same statistics
  of the plant's drive handler and the DAQ's sensor handler (proto/loopstats.py: lateness
  of a block's arrival against the fastest transit, execution per block, blocks whose
  handling took longer than their ticks).
- host_stall_*: the same host running a bare spin loop, for comparison.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import threading
import time
from pathlib import Path

from microvib import tls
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


def _cpu_s(pid: int | None = None) -> float:
    """CPU time of process pid (all its threads; None: this process), s."""
    if pid is None:
        t = os.times()
        return t.user + t.system
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _jog_and_time(lab: Lab, duration_s: float, timeout_s: float,
                  peers: dict[str, LatestValue] | None = None,
                  cpu_s: dict[str, float] | None = None
                  ) -> tuple[float, m.ControllerStatus]:
    """Run a Jog; returns (emulated s / wall s, last status); `peers` (name -> holder)
    receive the latest plant and DAQ status meanwhile; `cpu_s` gets each lab process's CPU
    time over the jog, s."""
    assert lab.link is not None
    status = LatestValue()
    done = threading.Event()
    peer_subs = [lab.link.subscribe(getattr(lab.link.keys, f"{name}_status"),
                                    Codec(cls), holder.set)
                 for name, holder in (peers or {}).items()
                 for cls in [m.PlantStatus if name == "plant" else m.DaqStatus]]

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
    pids = {name: child.pid for name, child in lab.children.items() if child.pid}
    cpu0 = {name: _cpu_s(pid) for name, pid in pids.items()}
    k_start = int(reply.data.get("k", 0))
    time.sleep(0.3)
    done.clear()
    done.wait(timeout_s)
    wall = time.perf_counter() - t0
    if cpu_s is not None:
        cpu_s.update({name: _cpu_s(pid) - cpu0[name] for name, pid in pids.items()})
    st = status.get()
    sub.undeclare()
    time.sleep(0.5)  # the peers' next status covers the whole jog
    for peer in peer_subs:
        peer.undeclare()
    return (st.k - k_start) / m.TICK_RATE_HZ / wall, st


def pipeline_rtf(block_ticks: int, duration_s: float,
                 cpu_s: dict[str, float] | None = None, direct: bool = False) -> float:
    """The pass-through pipeline's RTF at this block size; `cpu_s` gets each process's
    CPU time over the jog, s. direct: the block processes linked to each other (mutual TLS,
    certificates made for the run), not only through the router."""
    with tempfile.TemporaryDirectory() as tmp:
        tls_dir = str(tls.make(Path(tmp) / "certs")) if direct else None
        opts = LabOptions(port=_free_port(), rig_key=f"bench{block_ticks}", pace="fast",
                          plant_model="passthrough", ui_port=_free_port(),
                          log_dir=Path(tmp) / "logs", recordings_dir=str(Path(tmp) / "runs"),
                          extra_env={"MICROVIB_CONTROLLER_BLOCK_TICKS": str(block_ticks)},
                          tls_dir=tls_dir, direct=direct)
        with Lab(opts) as lab:
            rtf, _ = _jog_and_time(lab, duration_s, timeout_s=600, cpu_s=cpu_s)
    return rtf


def realtime_lateness(duration_s: float, suffix: str = "", hogs: int = 0,
                      realtime_scheduling: bool = True) -> dict[str, float]:
    """A realtime jog of duration_s: the PLC task's lateness and overruns, and whether it
    completed. hogs: that many CPU hogs (`while :; do :; done`) beside it;
    realtime_scheduling False: the lab under normal scheduling (MICROVIB_REALTIME=0)."""
    env = {"MICROVIB_CONTROLLER_STATS_WINDOW_BLOCKS": "200000",
           "MICROVIB_REALTIME": "1" if realtime_scheduling else "0"}
    hog_procs = [subprocess.Popen(["bash", "-c", "while :; do :; done"]) for _ in range(hogs)]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            opts = LabOptions(port=_free_port(), rig_key=f"benchrt{suffix}", pace="realtime",
                              ui_port=_free_port(), log_dir=Path(tmp) / "logs",
                              recordings_dir=str(Path(tmp) / "runs"), extra_env=env)
            peers = {"plant": LatestValue(), "daq": LatestValue()}
            with Lab(opts) as lab:
                _, st = _jog_and_time(lab, duration_s, timeout_s=duration_s * 3 + 30,
                                      peers=peers)
    finally:
        for proc in hog_procs:  # ended by pid, whatever happened
            proc.kill()
            proc.wait(5)
    task = st.task
    out = {
        f"realtime_lateness_p50_us{suffix}": task.lateness_p50_us,
        f"realtime_lateness_p99_us{suffix}": task.lateness_p99_us,
        f"realtime_lateness_max_us{suffix}": task.lateness_max_us,
        f"realtime_overrun_fraction{suffix}": task.exceed_count / max(task.cycle_count, 1),
        f"realtime_slip_count{suffix}": float(task.slip_count),
        f"realtime_slipped_s{suffix}": task.slipped_ms / 1e3,
        # 0: the jog aborted
        f"realtime_completed{suffix}": float(st.sequencer_state == Seq.IDLE),
        f"realtime_block_ticks{suffix}": float(st.block_ticks),
    }
    for name, holder in peers.items():
        loop = getattr(holder.get(), "loop", None)
        if loop is None:
            continue
        out.update({f"realtime_{name}_lateness_p99_us{suffix}": loop.lateness_p99_us,
                    f"realtime_{name}_lateness_max_us{suffix}": loop.lateness_max_us,
                    f"realtime_{name}_max_exec_us{suffix}": loop.max_exec_run_us,
                    f"realtime_{name}_exceed_fraction{suffix}":
                        loop.exceed_count / max(loop.cycle_count, 1)})
    return out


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
    cpu: dict[str, float] = {}
    cpu_direct: dict[str, float] = {}
    b250_s = 10.0 if quick else 120.0
    out = {
        "pipeline_rtf_b50": pipeline_rtf(50, 5.0 if quick else 20.0),
        "pipeline_rtf_b250": pipeline_rtf(250, b250_s, cpu),
        "pipeline_rtf_b250_direct": pipeline_rtf(250, b250_s, cpu_direct, direct=True),
    }
    # where the fast block's time goes: each process's CPU per 250-tick block, us
    blocks = b250_s * m.TICK_RATE_HZ / 250
    for suffix, spent in (("", cpu), ("_direct", cpu_direct)):
        out |= {f"pipeline_cpu_us_per_block_b250{suffix}_{name}": 1e6 * s / blocks
                for name, s in spent.items()}
    jog_s = 10.0 if quick else 60.0
    out.update(realtime_lateness(jog_s))
    out.update(realtime_lateness(jog_s, "_hogs", hogs=2))
    out.update(realtime_lateness(jog_s, "_normal", realtime_scheduling=False))
    out.update(host_stalls(2.0 if quick else 10.0))
    return out
