"""Process crashes mid-run (SIGKILL by pid), checked from the data in emulated ticks.

Fast pacing with B = 25 ticks and the default credit window (W = 8 blocks): the controller
is at most W * B = 200 ticks (40 ms) ahead of the feedback it has, so "noticed within 100 ms
emulated" is a claim about detection, not about the pipeline's depth. (With the default
B = 250 the window alone is 400 ms of emulated time in flight.)
"""

from __future__ import annotations

import json
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from microvib.proto import messages as m
from microvib.proto import runfile
from tests.conftest import wait_for
from tests.reliability.kit import (
    FS,
    applied,
    command,
    end_tick,
    first_zero_tick,
    force,
    jog,
    kill,
    lab_options,
    respawn,
    running_lab,
)

pytestmark = pytest.mark.integration
LIMIT_TICKS = round(0.1 * FS)  # 100 ms emulated


def _jog_until(lab, obs, emulated_s: float) -> str:
    obs.wait_op()
    reply = jog(lab, 600.0)
    k0 = int(reply.data["k"])
    wait_for(lambda: obs.count("sensors") and obs.last("sensors").k0 >= k0 + emulated_s * FS,
             60, "the jog to run")
    return str(reply.data["run_uid"])


def _fault_event(obs, after: int, cause: str) -> m.Event:
    evs = wait_for(lambda: [e for e in obs.events_of("events", "fault", after)], 30,
                   f"a fault event ({cause})")
    assert cause in evs[0].message, evs[0]
    return evs[0]


def _closed_recording(obs, run_uid: str) -> tuple[m.Event, str]:
    opened = [e for e in obs.get("daq_events") if e.kind == "recording_opened"
              and e.data.get("run_uid") == run_uid]
    assert opened, "the DAQ opened a recording for the run"
    path = str(opened[0].data["path"])
    closed = wait_for(lambda: [e for e in obs.get("daq_events") if e.kind == "recording_closed"
                               and e.data.get("path") == path], 20, "recording closed")
    return closed[0], path


def test_plant_sigkill_faults_closes_the_recording_and_the_lab_recovers(tmp_path: Path) -> None:
    with running_lab(lab_options(tmp_path, "pk")) as (lab, obs):
        run_uid = _jog_until(lab, obs, 1.0)
        n_ev, n_st = obs.count("events"), obs.count("status")
        kill(lab, "plant")
        fault = _fault_event(obs, n_ev, "plant lost")
        st = obs.wait_state({"FAULT"}, 30, n_st)
        last_sensor = end_tick(obs.get("sensors"))
        latency = fault.k - last_sensor
        print(f"plant lost noticed {1000 * latency / FS:.0f} ms emulated after the last "
              f"sensor block (k {last_sensor} -> fault at k {fault.k})")
        assert 0 <= latency <= LIMIT_TICKS
        assert st.fault_cause == "plant lost"
        stop = wait_for(lambda: [d for d in obs.get("run") if d.kind == "stop"
                                 and d.run_uid == run_uid], 20, "the run's stop document")
        assert stop[0].exit_status == "fault" and stop[0].reason == "plant lost"
        closed, path = _closed_recording(obs, run_uid)
        assert closed.data["status"] == "fault" and "plant lost" in closed.message
        with runfile.open_run(path) as f:
            status = f["run/status"][0]
            assert status["status"] == b"fault" and status["reason"] == b"plant lost"
            assert runfile.check_ticks(f, "accel6")["ok"] == 1

        # A new plant process for the same rig key: the controller asks plant/info again
        # (I/O back through PREOP), the operator resets and runs without restarting others.
        n_ev, n_st, n_sens = obs.count("events"), obs.count("status"), obs.count("sensors")
        respawn(lab, "plant")
        lab.wait_alive(("plant",), 30)
        wait_for(lambda: [e for e in obs.events_of("events", "io_state", n_ev)
                          if e.data.get("to") == "PREOP"], 30,
                 "the controller re-configured from the new plant's plant/info")
        assert command(lab, m.Reset()).ok
        obs.wait_op()
        reply = jog(lab, 1.0, leg=4)
        obs.wait_state({"IDLE", "READY"}, 60, obs.count("status"))
        done = [e for e in obs.events_of("events", "sequencer_state", n_ev)
                if e.data.get("to") in ("IDLE", "READY") and "jog complete" in e.message]
        assert done, "the second jog ran to completion"
        fresh = [b for b in obs.since("sensors", n_sens) if not b.free_running
                 and b.k0 >= int(reply.data["k"])]
        assert sum(b.n_ticks for b in fresh) >= FS
        assert max(np.abs(applied(b)[:, 3]).max() for b in fresh) > 1.0  # leg 4 moved
        assert obs.status().counters.get("feedback_foreign", 0) == 0


def test_daq_sigkill_ramps_down_faults_and_leaves_a_readable_recording(tmp_path: Path) -> None:
    with running_lab(lab_options(tmp_path, "dk")) as (lab, obs):
        run_uid = _jog_until(lab, obs, 1.0)
        path = str(next(e for e in obs.get("daq_events") if e.kind == "recording_opened"
                    and e.data.get("run_uid") == run_uid).data["path"])
        flushed_k = end_tick(obs.get("accel6"))
        time.sleep(1.2)  # > 2 flush intervals (0.5 s wall): flushed_k is on disk by now
        n_ev, n_st = obs.count("events"), obs.count("status")
        kill(lab, "daq")
        fault = _fault_event(obs, n_ev, "daq lost")
        obs.wait_state({"FAULT"}, 30, n_st)
        last_accel = end_tick(obs.get("accel6"))
        latency = fault.k - last_accel
        wait_for(lambda: obs.count("drive") and end_tick(obs.get("drive")) >= fault.k
                 + LIMIT_TICKS, 10, "the ramp's drive blocks")
        drive = [b for b in obs.get("drive") if b.k0 >= fault.k]
        ticks = np.concatenate([np.arange(b.k0, b.k0 + b.n_ticks) for b in drive])
        f = np.abs(np.concatenate([force(b) for b in drive])).max(axis=1)
        zero_at = int(ticks[f > 0][-1]) + 1 if np.any(f > 0) else fault.k  # then FAULT holds
        print(f"daq lost noticed {1000 * latency / FS:.0f} ms emulated after the last accel6 "
              f"block; drive zero {1000 * (zero_at - fault.k) / FS:.0f} ms after the fault")
        assert 0 <= latency <= LIMIT_TICKS
        assert f[0] > 0.0, "the jog was still driving when the DAQ died"
        assert zero_at - fault.k <= LIMIT_TICKS
        ramp = f[ticks < zero_at]  # the jog's sine under a cosine envelope going to zero
        assert ramp.max() <= 2.0 + 1e-9 and ramp[-len(ramp) // 10:].max() <= 0.05 * 2.0
        with runfile.open_run(path) as h5:  # the writer died: opens as of its last flush
            assert h5["run/status"][0]["status"] == b"running"
            for stream in ("accel6", "drive", "sensors"):
                acct = runfile.check_ticks(h5, stream)
                assert acct["ok"] == 1 and acct["gap_ticks"] == 0, (stream, acct)
                assert acct["last"] + 1 >= flushed_k, (stream, acct, flushed_k)
            _k, accel = runfile.read_stream(h5, "accel6")
            assert np.all(np.isfinite(accel)) and np.abs(accel).max() > 0
        assert runfile.summarize(path).status == "incomplete"


def _ui_state(port: int) -> dict:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/state", timeout=5) as r:
        return json.loads(r.read())["status"]


def test_controller_sigkill_plant_watchdog_zeroes_forces_and_ui_shows_it_gone(
        tmp_path: Path) -> None:
    opts = lab_options(tmp_path, "ck", services=("plant", "daq", "controller", "ui"))
    with running_lab(opts) as (lab, obs):
        run_uid = _jog_until(lab, obs, 1.0)
        wait_for(lambda: _ui_state(opts.ui_port)["services"]["controller"], 20,
                 "the UI to see the controller")
        n_sens = obs.count("sensors")
        kill(lab, "controller")
        wait_for(lambda: [b for b in obs.since("sensors", n_sens) if b.free_running
                          and b.k0 >= end_tick([c for c in obs.get("sensors")
                                                if not c.free_running]) + 2 * LIMIT_TICKS],
                 20, "the plant free-running past twice the watchdog time")
        blocks = obs.since("sensors", n_sens)
        k_end = end_tick([b for b in obs.get("sensors") if not b.free_running])  # last drive
        free = [b for b in blocks if b.free_running]
        assert free[0].k0 == k_end, "free-running continues the plant's clock"
        tripped = [b for b in free if b.watchdog_tripped]
        held = applied(free[0])[0]
        zero_at = first_zero_tick(free, 1e-9)
        assert zero_at is not None
        trip_ms, zero_ms = (1000 * (tripped[0].k0 - k_end) / FS,
                            1000 * (zero_at - k_end) / FS)
        print(f"plant watchdog: held {np.abs(held).max():.3g} N, tripped in the block "
              f"{trip_ms:.0f} ms after the last drive tick, forces < 1 nN {zero_ms:.1f} ms after")
        assert zero_at - k_end <= LIMIT_TICKS
        assert np.abs(held).max() > 0.0
        # The UI's web API shows the controller gone; the DAQ closed the run's recording.
        state = wait_for(lambda: (s := _ui_state(opts.ui_port)) and not
                         s["services"]["controller"] and s, 20, "the UI to drop the controller")
        assert state["controller"] is None and state["services"]["plant"]
        assert any(e["kind"] == "presence" and e["message"] == "controller gone"
                   for e in state["events"])
        closed, _ = _closed_recording(obs, run_uid)
        assert closed.data["status"] == "fault" and "controller lost" in closed.message
