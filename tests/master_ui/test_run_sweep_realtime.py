"""A short sweep in realtime pacing (issue 17: "runs in realtime pacing where realtime
holds"): `microvib run` on a private realtime lab, 5-10 Hz on x at 12 oct/min, driven
from the paper rig's model FRF (`--frf`: the multisine identification would cost its 48
emulated s in wall time too). The band's low end is the task's heaviest: 6-cycle
tracking windows of 1.2 s, hundreds of the task's blocks each, and the settle at 5 Hz
just above the suspension modes.

The run must end with the profile within its bands (as in fast pacing), its emulated
time kept to the wall clock, and the task's stalls (slips: the deadlines moved on) under
2 % of the run. On a host where realtime cannot hold (`microvib doctor`) the
run may abort on the 100 ms feedback watchdog: the failure message carries the probe's
verdict.

Before the run, `microvib run` checks and loads the sweep: those commands' predictions
are prepared away from the task (they had stalled it 60-94 ms at every start, a CI
failure on a slower host), and no block of the task may take as long as the plant's 50
ms drive watchdog.

The DAQ records, as in a user's run: at the former 10-tick realtime block its recording
stalled accel6 past the watchdog on this 2-core host and this test ran with the recording
off; at the 25-tick default it holds.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from microvib.proto import realtime as rt
from microvib.proto.sweepspec import SweepSpec, load_any
from tests.master_ui.sweep_check import check_recording

pytestmark = pytest.mark.integration

LOW = """
mode = "sweep"
name = "rt-low"
start_hz = 5.0
end_hz = 10.0
rate_oct_min = 12.0
settle_s = 1.0
profile = [{ axis = "x", breakpoints = [{ freq_hz = 5.0, amp = 1.0 }] }]
"""


def _cli(args: list[str], cwd: Path, timeout_s: float, env: dict[str, str] | None = None
         ) -> subprocess.CompletedProcess[str]:
    try:
        return subprocess.run([sys.executable, "-m", "microvib.cli", *args], cwd=cwd,
                              capture_output=True, text=True, timeout=timeout_s,
                              env={**os.environ, **(env or {})})
    except subprocess.TimeoutExpired as exc:  # (the child is killed by subprocess.run)
        text = "".join(x if isinstance(x, str) else (x or b"").decode(errors="replace")
                       for x in (exc.stdout, exc.stderr))  # bytes, whatever text= said
        pytest.fail(f"microvib {args[0]} still running after {timeout_s:g} s:\n{text}")


def test_a_short_sweep_runs_in_realtime_pacing(tmp_path: Path) -> None:
    (tmp_path / "s.toml").write_text(LOW)
    freqs = ",".join(f"{f:.4f}" for f in np.geomspace(5.0, 10.0, 25))
    model = _cli(["frf-model", "--freqs", freqs, "--json"], tmp_path, 120)
    assert model.returncode == 0, model.stderr
    (tmp_path / "frf.json").write_text(model.stdout)
    out = _cli(["run", "s.toml", "--pace", "realtime", "--frf", "frf.json", "--json",
                "r.json", "--quiet", "--log-dir", "logs"], tmp_path, 240)
    host = rt.examine(0.5)
    why = f"host realtime_ready={host['realtime_ready']} {host.get('reasons', [])}"
    assert out.returncode == 0, f"{why}\n{out.stdout}{out.stderr}"
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["status"] == "pass", why
    x = doc["sweep"]["x"]
    assert x["max_abs_dev_db"] < 1.0 and x["notched_bands"] == []
    (run,) = doc["runs"]
    task = run["task"]
    assert run["pace"] == "realtime" and task is not None
    # a stall on a busy host moves the deadlines on (a slip, no burst): a few are
    # tolerated, not a drift of the emulated clock behind the wall clock
    assert task["slipped_ms"] < 0.02 * 1e3 * doc["timing"]["emulated_s"], (why, task)
    # and no block of the task (the test's Check and Load before the run included) as long
    # as the plant's 50 ms drive watchdog: their predictions took 60-94 ms in the task's
    # block once (now prepared on a thread of their own)
    assert task["max_exec_us"] < 50e3, (why, task)
    # the recording is whole, and an estimate from its raw channels agrees with it
    (spec,) = load_any(tmp_path / "s.toml")
    assert isinstance(spec, SweepSpec)
    check = check_recording(tmp_path / run["recording"], spec, "x")
    assert len(check.freq_hz) > 5 and np.abs(check.dev_db()).max() < 1.0
    assert np.median(np.abs(check.agreement_db())) < 2e-3
    # realtime pacing: emulated time follows the wall clock (the lab's start-up aside)
    timing = doc["timing"]
    assert 0.8 < timing["emulated_s"] / timing["wall_s"] < 1.05, timing
    print(f"realtime sweep: {timing['emulated_s']:.1f} s emulated in {timing['wall_s']:.1f} s "
          f"wall, max |dev| {x['max_abs_dev_db']:.3f} dB, task max exec in the run "
          f"{task['max_exec_run_us']:.0f} us, {task['exceed_count']} exceeds of "
          f"{task['cycle_count']} cycles, lateness p99 {task['lateness_p99_us']:.0f} us, "
          f"{task['slip_count']} slips ({task['slipped_ms']:.0f} ms)")
