"""Issue 14, finding 3: the latched safe state after a plant watchdog trip.

Before: after a 3 s SIGSTOP of the controller, the plant's watchdog zeroed the legs, then
the controller brought its I/O up with a new epoch and the plant applied the rest of its
abort ramp (applied force 0 -> 0.49 N). Now no block of any epoch or session drives the
legs until the operator's Reset and a new motion (driver.rules.SafeLatch)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from microvib.driver.rules import SafeLatch
from microvib.proto import messages as m
from tests.conftest import wait_for
from tests.reliability.kit import BUSY, applied, command, jog, lab_options, running_lab

A, B = 11, 22  # two controller sessions


def test_the_latch_holds_until_a_newer_motion():
    latch = SafeLatch()
    assert latch.admit(A, 3)
    assert latch.trip() and not latch.trip()  # latches once
    # the same motion of the same session, any epoch: refused (answered at zero force)
    assert not latch.admit(A, 3) and not latch.admit(A, 2) and latch.latched
    assert not latch.admit(B, 0)  # a restarted controller's bring-up: no motion yet
    assert latch.admit(A, 4) and not latch.latched  # Reset + a new start
    assert latch.admit(A, 4)
    latch.trip()
    assert latch.admit(B, 1)  # a new session's first motion (begun by an operator)


def _reset_until_ok(lab, timeout_s: float = 30.0) -> None:
    def ok() -> bool:
        return command(lab, m.Reset()).ok
    wait_for(ok, timeout_s, "a Reset to be accepted")


@pytest.mark.integration
@pytest.mark.parametrize("stop_s", [3.0])
def test_a_frozen_controller_does_not_re_energise_the_legs(tmp_path: Path, stop_s: float):
    opts = lab_options(tmp_path, "latch", block_ticks=25)
    with running_lab(opts) as (lab, obs):
        obs.wait_op()
        jog(lab, 600.0, leg=2, amplitude_n=2.0)
        wait_for(lambda: obs.count("sensors") and np.abs(applied(obs.last("sensors"))).max()
                 > 0.5, 60, "the jog to drive leg 2")
        n_sens, n_pev = obs.count("sensors"), obs.count("plant_events")
        pid = lab.children["controller"].pid
        os.kill(pid, signal.SIGSTOP)
        try:
            wait_for(lambda: obs.events_of("plant_events", "safe_latched", n_pev), 20,
                     "the plant's watchdog to trip and latch")
            time.sleep(stop_s)  # the freeze itself: how long the controller stays stopped
        finally:
            os.kill(pid, signal.SIGCONT)
        st = wait_for(lambda: (s := obs.status()) is not None and s.sequencer_state not in BUSY
                      and s.sequencer_state in ("FAULT", "ABORTED") and s, 60,
                      "the controller to end the motion after the freeze")
        time.sleep(1.0)  # let its resumed blocks (ramp, new epoch) reach the plant
        blocks = obs.since("sensors", n_sens)
        first_trip = next(i for i, b in enumerate(blocks) if b.watchdog_tripped)
        zero_from = next(i for i in range(first_trip, len(blocks))
                         if np.abs(applied(blocks[i])).max() < 1e-6)
        after = blocks[zero_from:]
        peak = max(np.abs(applied(b)).max() for b in after)
        resumed = [b for b in after if not b.free_running]
        print(f"after the trip: {len(after)} sensor blocks ({len(resumed)} answering the "
              f"resumed controller), peak applied force {peak:.3g} N; controller "
              f"{st.sequencer_state}: {st.fault_cause}")
        assert resumed, "the resumed controller's blocks were answered (at zero force)"
        assert peak < 1e-6, f"{peak} N applied after the watchdog trip before a Reset"
        assert all(b.watchdog_tripped for b in resumed)
        # Reset and a new motion: the legs are driven again
        n_sens = obs.count("sensors")
        _reset_until_ok(lab)
        obs.wait_op()
        reply = jog(lab, 1.0, leg=4, amplitude_n=2.0)
        wait_for(lambda: [b for b in obs.since("sensors", n_sens) if not b.free_running
                          and b.k0 >= int(reply.data["k"]) and np.abs(applied(b)[:, 3]).max()
                          > 1.0], 60, "the new jog to drive leg 4")
        assert obs.events_of("plant_events", "safe_released", n_pev)
