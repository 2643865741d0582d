"""Soak: the whole lab for 30 emulated minutes in fast pacing (quick: 3), the DAQ recording.

A Jog (a sine on one leg, the pipeline's full path: controller -> plant -> DAQ -> controller,
recorded) runs for the whole time; the router and every service are real processes.

- soak_rss_growth_mb_max: the largest RSS growth of any process (router, plant, DAQ,
  controller, UI), MB, from a baseline taken once 10 % of the run (at least 30 emulated s)
  has passed (start-up allocations, compiled code and buffers settled) to the end.
- soak_lost_blocks: blocks lost anywhere in the loop: drive blocks the plant did not get,
  sensor blocks the DAQ did not get, accel6 blocks the controller did not get (from the
  services' own counters), plus the controller's feedback_missing, the DAQ's gaps, the
  plant's stale drops and the recording's gaps.
- soak_rss_growth_mb_<service>, soak_emulated_s, soak_wall_s, soak_rtf (emulated s per
  wall s), soak_recorded_ticks.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from microvib.master_ui.shell.lab import Lab, LabOptions
from microvib.master_ui.shell.net import free_port, unique_rig_key
from microvib.polling import wait_for
from microvib.proto import messages as m
from microvib.proto.codec import Codec
from microvib.proto.states import ACTIVE, Io
from microvib.proto.transport import LatestValue, send_command

SERVICES = ("plant", "daq", "controller", "ui")


def rss_mb(pid: int) -> float:
    """Resident set size of a process, MB (0 when it is gone)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


class _Statuses:
    def __init__(self, lab: Lab) -> None:
        assert lab.link is not None
        link = lab.link
        self.ctl, self.plant, self.daq = LatestValue(), LatestValue(), LatestValue()
        self.subs = [link.subscribe(link.keys.controller_status, Codec(m.ControllerStatus),
                                    self.ctl.set),
                     link.subscribe(link.keys.plant_status, Codec(m.PlantStatus), self.plant.set),
                     link.subscribe(link.keys.daq_status, Codec(m.DaqStatus), self.daq.set)]

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


def _lost(ctl: m.ControllerStatus, plant: m.PlantStatus, daq: m.DaqStatus
          ) -> dict[str, float]:
    """Lost blocks by where they went missing."""
    c = ctl.counters
    return {"soak_lost_drive": max(0, c.get("blocks_out", 0) - plant.blocks_in),
            "soak_lost_sensors": max(0, plant.blocks_in - daq.blocks_in),
            "soak_lost_accel6": max(0, daq.blocks_in - c.get("blocks_in", 0)),
            "soak_feedback_missing": c.get("feedback_missing", 0),
            "soak_daq_gaps": daq.gaps, "soak_plant_stale": plant.stale_dropped}


def _recorded(recordings: Path) -> tuple[int, int]:
    """(accel6 ticks, gap rows) over the run files written."""
    from microvib.proto import runfile

    ticks = gaps = 0
    for run in runfile.list_runs(recordings):
        ticks += run.ticks
        gaps += run.gaps
    return ticks, gaps


def soak(emulated_s: float) -> dict[str, float]:
    with tempfile.TemporaryDirectory(prefix="microvib-soak-") as tmp:
        recordings = Path(tmp) / "runs"
        opts = LabOptions(port=free_port(), rig_key=unique_rig_key("soak"), pace="fast",
                          ui_port=free_port(), log_dir=Path(tmp) / "logs",
                          recordings_dir=str(recordings), services=SERVICES)
        with Lab(opts) as lab:
            st = _Statuses(lab)
            try:
                out = _run(lab, st, emulated_s)
            finally:
                st.close()
        ticks, gaps = _recorded(recordings)
    out["soak_recorded_ticks"] = float(ticks)
    out["soak_lost_blocks"] += gaps
    return out


def _run(lab: Lab, st: _Statuses, emulated_s: float) -> dict[str, float]:
    assert lab.link is not None
    wait_for(lambda: (s := st.ctl.get()) is not None and s.io_state == Io.OP
             and s.sequencer_state not in ACTIVE, 60, "controller in OP", poll_s=0.1)
    reply = send_command(lab.link, m.Jog(leg=3, freq_hz=20.0, amplitude_n=2.0,
                                         duration_s=emulated_s))
    if not reply.ok:
        raise RuntimeError(f"soak: jog refused: {reply.error}")
    k0, n_ticks = int(reply.data["k"]), round(emulated_s * m.TICK_RATE_HZ)
    t0 = time.monotonic()
    pids = {name: p.pid for name, p in lab.children.items()}
    timeout = emulated_s + 300.0  # slower than real time would be a failure anyway
    settle = max(n_ticks // 10, 30 * m.TICK_RATE_HZ)  # buffers, caches, compiled code
    wait_for(lambda: st.ctl.get().k >= k0 + settle, timeout, "the baseline", poll_s=0.1)
    base = {name: rss_mb(pid) for name, pid in pids.items()}
    wait_for(lambda: (s := st.ctl.get()).k >= k0 + n_ticks and s.sequencer_state not in ACTIVE,
             timeout, "the end of the run", poll_s=0.5)
    wall = time.monotonic() - t0
    growth = {name: rss_mb(pid) - base[name] for name, pid in pids.items()}
    # The three statuses come at ~5 Hz each, not at the same instant: a real loss stays,
    # a status that has not caught up yet goes away within a few periods.
    deadline = time.monotonic() + 5.0
    while True:
        time.sleep(0.5)
        ctl, plant, daq = st.ctl.get(), st.plant.get(), st.daq.get()
        lost = _lost(ctl, plant, daq)
        if not any(lost.values()) or time.monotonic() > deadline:
            break
    out = {"soak_rss_growth_mb_max": max(growth.values()),
           "soak_lost_blocks": float(sum(lost.values())), **lost,
           "soak_emulated_s": (ctl.k - k0) / m.TICK_RATE_HZ, "soak_wall_s": wall,
           "soak_rtf": (ctl.k - k0) / m.TICK_RATE_HZ / wall}
    out.update({f"soak_rss_growth_mb_{name}": g for name, g in growth.items()})
    return out


def run_bench(quick: bool = False) -> dict[str, float]:
    return soak(180.0 if quick else 1800.0)
