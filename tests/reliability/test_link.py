"""Link loss between the plant and the rest of the lab: the plant reaches the router through
a TCP proxy that the test cuts (nothing moves and nothing is reset, as with a pulled cable:
Zenoh notices only by its lease) and restores.

- fast pacing, a cut longer than the lease: the controller faults within 100 ms emulated,
  the recording closes with the cause; after the link is back the controller re-reads
  plant/info, the operator resets and runs again, and drive blocks replayed from before
  the cut are dropped as stale and counted (PlantStatus.stale_dropped, stale_dropped events).
- realtime pacing, a cut shorter than the lease: every drive block held up by the cut
  arrives after the plant's watchdog tripped; none is applied (no rewind into ticks the plant
  already lived), each is counted as stale.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from microvib.proto import messages as m
from microvib.proto.codec import Codec
from tests.conftest import wait_for
from tests.reliability.kit import (
    FS,
    LinkCutter,
    applied,
    command,
    end_tick,
    jog,
    lab_options,
    raw_session,
    respawn,
    running_lab,
)

pytestmark = pytest.mark.integration
LIMIT_TICKS = round(0.1 * FS)


def _plant_through(lab, cutter: LinkCutter) -> None:
    respawn(lab, "plant", {"MICROVIB_CONNECT": cutter.endpoint})
    lab.wait_alive(("plant",), 30)


def test_fast_link_loss_faults_recovers_and_drops_replayed_blocks(tmp_path: Path) -> None:
    # A short abort ramp: each of its blocks waits out the feedback timeout (nobody answers).
    env = {"MICROVIB_CONTROLLER_PLC": json.dumps({"abort_ramp_s": 0.02})}
    opts = lab_options(tmp_path, "lf", services=("daq", "controller"), env=env)
    with running_lab(opts) as (lab, obs):
        cutter = LinkCutter(opts.port, tmp_path)
        try:
            _plant_through(lab, cutter)
            obs.wait_op()
            reply = jog(lab, 600.0)
            run_uid, k_jog = str(reply.data["run_uid"]), int(reply.data["k"])
            wait_for(lambda: obs.count("sensors") and obs.last("sensors").k0 >= k_jog + FS,
                     60, "the jog to run")
            n_ev, n_st = obs.count("events"), obs.count("status")
            t_cut = time.monotonic()
            cutter.cut()
            fault = wait_for(lambda: obs.events_of("events", "fault", n_ev), 15,
                             "the controller's fault")[0]
            print(f"fault after {time.monotonic() - t_cut:.2f} s wall")
            assert fault.message == "plant lost"
            last = end_tick(obs.get("sensors"))
            print(f"link loss noticed {1000 * (fault.k - last) / FS:.0f} ms emulated after the "
                  f"last sensor block")
            assert 0 <= fault.k - last <= LIMIT_TICKS
            obs.wait_state({"FAULT"}, 30, n_st)
            stop = wait_for(lambda: [d for d in obs.get("run") if d.kind == "stop"
                                     and d.run_uid == run_uid], 20, "the stop document")[0]
            assert (stop.exit_status, stop.reason) == ("fault", "plant lost")
            wait_for(lambda: [e for e in obs.get("daq_events") if e.kind == "recording_closed"
                              and e.data.get("status") == "fault"
                              and "plant lost" in e.message], 20, "the recording closed")
            before_cut = [b for b in obs.get("drive") if b.k0 < k_jog + FS]

            old_epoch = obs.last("drive").epoch
            n_ev, n_sens = obs.count("events"), obs.count("sensors")
            n_ps = obs.count("plant_status")
            cutter.restore()
            wait_for(lambda: [e for e in obs.events_of("events", "io_state", n_ev)
                              if e.data.get("to") == "PREOP"], 30,
                     "the controller re-reading plant/info of the reconnected plant")
            # What the controller sent while the link was down (its abort ramp), if the link
            # delivers it after the plant's watchdog tripped, is stale: never applied.
            stale = obs.last("plant_status").stale_dropped if obs.since("plant_status", n_ps) \
                else 0
            print(f"{stale} held-up drive blocks dropped as stale")
            assert not [b for b in obs.since("sensors", n_sens)
                        if not b.free_running and b.drive_epoch == old_epoch], \
                "a drive block of the session before the cut was applied after the trip"
            assert command(lab, m.Reset()).ok
            obs.wait_op()
            k_again = int(jog(lab, 0.5).data["k"])
            obs.wait_state({"IDLE", "READY"}, 60, obs.count("status"))
            fresh = [b for b in obs.since("sensors", n_sens) if not b.free_running
                     and b.k0 >= k_again]
            assert sum(b.n_ticks for b in fresh) >= 0.5 * FS
            assert max(np.abs(applied(b)).max() for b in fresh) > 0.5
            _replay_is_dropped(lab, obs, before_cut[-8:])
        finally:
            cutter.close()


def _replay_is_dropped(lab, obs, old: list[m.DriveBlock]) -> None:
    """Drive blocks from before the cut, delivered again (a network replay): dropped."""
    n_ps, n_pe, n_sens = obs.count("plant_status"), obs.count("plant_events"), \
        obs.count("sensors")
    base = wait_for(lambda: obs.since("plant_status", n_ps), 5, "a plant status")[-1]
    session = raw_session(lab, "controller")
    try:
        pub = session.declare_publisher(lab.link.keys.drive,
                                        congestion_control=zenoh.CongestionControl.BLOCK)
        wait_for(lambda: pub.matching_status.matching, 10, "the plant's subscription")
        codec = Codec(m.DriveBlock)
        for b in old:
            pub.put(codec.encode(b))
        wait_for(lambda: obs.last("plant_status").stale_dropped >= base.stale_dropped
                 + len(old), 10, "the replayed blocks counted as stale")
    finally:
        session.close()
    assert obs.last("plant_status").stale_dropped == base.stale_dropped + len(old)
    assert obs.last("plant_status").blocks_in == base.blocks_in + len(old)
    stale_events = [e for e in obs.since("plant_events", n_pe) if e.kind == "stale_dropped"]
    assert {e.data["k0"] for e in stale_events} <= {b.k0 for b in old} and stale_events
    old_k0 = {b.k0 for b in old}
    assert not [b for b in obs.since("sensors", n_sens) if b.k0 in old_k0], "never applied"


def _jog_when_op(lab, obs, timeout_s: float = 30.0) -> int:
    """Start a jog; in realtime pacing on a loaded machine the I/O may drop to SAFEOP for a
    moment (a stall beyond the feedback watchdog), so retry until it is accepted."""
    def attempt() -> int | None:
        obs.wait_op()
        reply = command(lab, m.Jog(leg=2, freq_hz=7.0, amplitude_n=2.0,
                                   duration_s=600.0))
        return int(reply.data["k"]) if reply.ok else None
    return wait_for(attempt, timeout_s, "a jog accepted", poll_s=0.2)


def _warm_up(lab, obs) -> None:
    """A first short jog: whatever the first drive costs once (compiled kernels loading,
    first allocations) happens here, not in the measured run."""
    k = _jog_when_op(lab, obs)
    command(lab, m.Abort(reason="warm-up done"))
    wait_for(lambda: (st := obs.status()) and st.k > k and st.sequencer_state in
             ("ABORTED", "IDLE", "READY"), 20, "the warm-up jog to end")
    if obs.status().sequencer_state == "ABORTED":
        assert command(lab, m.Reset()).ok


def test_realtime_blocks_held_up_by_a_cut_are_stale_not_applied(tmp_path: Path) -> None:
    opts = lab_options(tmp_path, "lr", pace="realtime", block_ticks=None,
                       services=("daq", "controller"))
    light = ("sensors", "events", "status", "plant_status", "plant_events")  # not 3 kHz more
    with running_lab(opts, light) as (lab, obs):
        cutter = LinkCutter(opts.port, tmp_path)
        try:
            _plant_through(lab, cutter)
            _warm_up(lab, obs)
            k_jog = _jog_when_op(lab, obs)
            wait_for(lambda: obs.count("sensors") and obs.last("sensors").k0 >= k_jog
                     + 0.5 * FS, 30, "the jog to run")
            n_sens, n_ev = obs.count("sensors"), obs.count("events")
            base = obs.last("plant_status")
            cutter.cut()
            time.sleep(0.6)  # well within the 1 s lease: no session is closed
            cutter.restore()

            def back() -> bool:
                later = obs.since("sensors", n_sens)
                trip = next((i for i, b in enumerate(later) if b.watchdog_tripped), None)
                return trip is not None and any(not b.free_running for b in later[trip:]) \
                    and obs.last("plant_status").stale_dropped > base.stale_dropped
            wait_for(back, 20, "the plant back on fresh drive blocks after its watchdog trip")
            _check_no_late_block_applied(obs, n_sens, n_ev)
        finally:
            cutter.close()


def _check_no_late_block_applied(obs, n_sens: int, n_ev: int) -> None:
    blocks = obs.since("sensors", n_sens)
    i_trip = next(i for i, b in enumerate(blocks) if b.watchdog_tripped)
    k_free_start = next(b for b in blocks if b.free_running).k0
    later = blocks[i_trip:]
    i_fresh = next(i for i, b in enumerate(later) if not b.free_running)
    k_lived = end_tick(later[:i_fresh])  # the plant's own clock when drive came back
    first_fresh = later[i_fresh]
    assert first_fresh.k0 >= k_lived, (
        f"a held-up drive block (k0 {first_fresh.k0}) was applied over ticks the plant had "
        f"already free-run ({k_free_start}..{k_lived})")
    rewinds = [e for e in obs.get("plant_events") if e.kind == "rewind"
               and k_free_start <= e.data.get("k0", -1) < k_lived]
    assert not rewinds
    stale = [e for e in obs.get("plant_events") if e.kind == "stale_dropped"
             and k_free_start - FS <= e.data.get("k0", -1) < k_lived]
    assert stale, "the held-up blocks were counted as stale"
    noticed = obs.events_of("events", "abort", n_ev) + obs.events_of("events", "fault", n_ev)
    detect = (f"controller noticed {1000 * (noticed[0].k - k_free_start) / FS:.0f} ms "
              f"emulated after the last fed-back tick ({noticed[0].message})" if noticed
              else "no run to abort")
    print(f"realtime cut: {detect}; plant free-ran {1000 * (k_lived - k_free_start) / FS:.0f}"
          f" ms, {obs.last('plant_status').stale_dropped} stale blocks dropped in all")
    if noticed:  # (a stall on a loaded machine may have ended the jog before the cut)
        assert noticed[0].k - k_free_start <= LIMIT_TICKS, "the block watchdog's 100 ms"
