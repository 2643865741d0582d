"""Issue 14, finding 5: recovery that works the first time.

- After a lost DAQ and a Reset, the next motion aborted at once ("no accel6 for 200 ms"):
  the I/O showed OP on feedback that had stopped (an idle fast task makes no blocks, so its
  watchdog never looked). Now Reset takes the outputs back to SAFEOP on stale feedback and
  the next motion starts on fresh feedback.
- After a plant restart the headless runner waited for OP before it sent Reset (OP never
  comes while FAULT is latched) and timed out after 30 s. Now `--reset-faults` resets
  first and the runner says what it waits for; without it, it stops at once saying why.
(A restarted controller whose clock is behind: tests/reliability/test_session.py.)"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from microvib.proto import messages as m
from tests.conftest import wait_for
from tests.reliability.kit import (
    applied,
    command,
    jog,
    kill,
    lab_options,
    respawn,
    running_lab,
)

pytestmark = pytest.mark.integration
SPEC = """name = "recovery"
ramp_s = 0.2
settle_s = 0.2
dwell_s = 0.5
[[lines]]
freq_hz = 80.0
x_mg = 5.0
[identification]
method = "multisine"
settle_s = 0.3
periods = 4
"""


def test_after_a_lost_daq_and_reset_the_next_motion_runs(tmp_path: Path) -> None:
    with running_lab(lab_options(tmp_path, "rd", block_ticks=25)) as (lab, obs):
        obs.wait_op()
        jog(lab, 600.0)
        wait_for(lambda: obs.count("accel6") > 20, 30, "the jog's feedback")
        n_st = obs.count("status")
        kill(lab, "daq")
        obs.wait_state({"FAULT"}, 30, n_st)
        respawn(lab, "daq")
        lab.wait_alive(("daq",), 30)
        time.sleep(1.0)  # the operator takes a moment: emulated time stands still (fast)
        assert command(lab, m.Reset()).ok
        obs.wait_op()
        n_ev, n_sens = obs.count("events"), obs.count("sensors")
        reply = jog(lab, 1.0, leg=5)
        obs.wait_state({"IDLE", "READY", "ABORTED", "FAULT"}, 60, obs.count("status"))
        ends = [e for e in obs.since("events", n_ev) if e.kind in ("abort", "fault")]
        assert not ends, [e.message for e in ends]
        moved = [b for b in obs.since("sensors", n_sens) if b.k0 >= int(reply.data["k"])
                 and np.abs(applied(b)[:, 4]).max() > 1.0]
        assert moved, "leg 5 moved"


def _run(lab, tmp_path: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    (tmp_path / "spec.toml").write_text(SPEC)
    return subprocess.run(
        [sys.executable, "-m", "microvib", "run", str(tmp_path / "spec.toml"), "--connect",
         lab.opts.endpoint, "--rig-key", lab.opts.rig_key, "--quiet", "--stall-timeout",
         "60", *extra], capture_output=True, text=True, timeout=240)


def test_the_headless_runner_resets_a_fault_when_asked(tmp_path: Path) -> None:
    with running_lab(lab_options(tmp_path, "rr")) as (lab, obs):
        obs.wait_op()
        jog(lab, 600.0)
        wait_for(lambda: obs.count("sensors") > 5, 30, "the jog")
        n_st = obs.count("status")
        kill(lab, "plant")
        obs.wait_state({"FAULT"}, 30, n_st)
        respawn(lab, "plant")
        lab.wait_alive(("plant",), 30)
        t0 = time.monotonic()
        out = _run(lab, tmp_path)  # not asked: stops at once, saying why
        assert out.returncode == 3 and "--reset-faults" in out.stderr, out.stderr
        assert time.monotonic() - t0 < 25, "it did not wait for an OP that cannot come"
        out = _run(lab, tmp_path, "--reset-faults")
        assert out.returncode in (0, 1), out.stdout + out.stderr
        assert "FAULT (plant lost): Reset" in out.stderr, out.stderr
