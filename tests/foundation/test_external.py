"""Outside plants (issue 15): `microvib lab --plant external` waits for a driver and tells
it what to use, `microvib run --connect` runs a test on that lab within 1 %, and the
controller notices a plant swap: Start after a swap refuses "plant changed since
identification", and a swap during a run (the next plant up before the old one leaves)
faults it with that cause."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from microvib.master_ui.shell.client import ControllerClient, Follower
from microvib.master_ui.shell.external import driver_env, external_options
from microvib.master_ui.shell.lab import Lab, LabOptions
from microvib.master_ui.shell.runner import TestRunner
from microvib.proto import messages as m
from microvib.proto.states import Seq
from microvib.proto.testspec import parse_spec
from tests.conftest import REPO, Processes, free_port, wait_for

pytestmark = pytest.mark.integration
DRIVER = [sys.executable, str(REPO / "examples" / "example_driver.py")]
SPEC = """name = "ext-x-80hz"
lines = [{ freq_hz = 80.0, x_mg = 50.0 }]
ramp_s = 0.5
settle_s = 0.5
dwell_s = 1.0
identification = { method = "stepped", level = 0.2, settle_s = 1.0, periods = 20 }
"""


def test_lab_external_and_run_connect(procs: Processes, tmp_path: Path) -> None:
    port, rig = free_port(), "extlabtest"
    lab = procs.start([sys.executable, "-m", "microvib", "lab", "--plant", "external",
                       "--pace", "fast", "--no-ads", "--port", str(port), "--ui-port",
                       str(free_port()), "--rig-key", rig, "--log-dir", str(tmp_path / "logs")],
                      "lab", env={"MICROVIB_DAQ_RECORDINGS_DIR": str(tmp_path / "runs")})
    wait_for(lambda: "alive/plant" in procs.log_text("lab") or lab.poll() is not None, 30.0,
             "the lab waiting for a plant")
    text = procs.log_text("lab")
    assert lab.poll() is None, text
    assert "plant=" not in text  # no simulated plant started
    env = dict(re.findall(r"export (\w+)=(\S+)", text))
    assert env["MICROVIB_RIG"] == rig and env["MICROVIB_USER"] == "plant"
    assert env["MICROVIB_CONNECT"] == f"tcp/127.0.0.1:{port}"
    procs.start(DRIVER, "driver", env=env)
    wait_for(lambda: "plant connected" in procs.log_text("lab"), 30.0, "plant connected")
    (tmp_path / "spec.toml").write_text(SPEC)
    out = subprocess.run([sys.executable, "-m", "microvib", "run", str(tmp_path / "spec.toml"),
                          "--connect", env["MICROVIB_CONNECT"], "--rig-key", rig, "--quiet",
                          "--json", str(tmp_path / "r.json")],
                         capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = json.loads((tmp_path / "r.json").read_text())["lines"]
    assert lines and max(abs(r["error_pct"]) for r in lines if r["target"]) < 1.0


def test_start_refuses_after_a_plant_swap(procs: Processes, tmp_path: Path) -> None:
    opts = external_options(LabOptions(port=free_port(), rig_key="swaptest", pace="fast",
                                       log_dir=tmp_path / "logs",
                                       services=("daq", "controller")))
    with Lab(opts) as lab:
        assert lab.link is not None
        driver = procs.start(DRIVER, "driver", env=driver_env(opts))
        follower = Follower(lab.link)
        runner = TestRunner(ControllerClient(lab.link.session, lab.link.keys), follower,
                            stall_s=60.0)
        runner.wait_ready(60.0)
        spec = parse_spec({"name": "swap", "lines": [{"freq_hz": 80.0, "x_mg": 50.0}],
                           "ramp_s": 0.5, "settle_s": 0.5, "dwell_s": 1.0,
                           "identification": {"settle_s": 1.0, "periods": 20}})
        client = runner.client
        client.must(m.LoadTest(spec_json=spec.model_dump_json()))
        mark = follower.mark()
        uid = str(client.must(m.Identify()).data["run_uid"])
        runner._wait_end(uid, mark, "identification")
        follower.wait_status({Seq.READY}, mark, 30.0)
        # the swap: this driver goes, another plant process comes on the same rig key
        mark = follower.mark()
        procs.stop(driver)
        procs.start([sys.executable, "-m", "microvib.plant_sim.shell.minimal_plant"],
                    "minimal", env=driver_env(opts))
        follower.wait_for(lambda: [e for e in follower.events_after(mark)
                                   if e.kind == "frf_invalidated"], 30.0, "frf_invalidated")
        st = follower.wait_status({Seq.FAULT, Seq.IDLE}, mark, 30.0)  # FAULT: "plant lost"
        if st.sequencer_state == "FAULT":
            client.must(m.Reset())
        runner.wait_ready(60.0)
        reply = client.send(m.Start())
        assert not reply.ok and "plant changed since identification" in reply.error
        # identified again on the new plant, started; a swap during the run faults it
        mark = follower.mark()
        uid = str(client.must(m.Identify()).data["run_uid"])
        runner._wait_end(uid, mark, "identification")
        follower.wait_status({Seq.READY}, mark, 30.0)
        # a run that lasts far longer than a new driver's start-up (its imports take 1-2 s of
        # a loaded host; 60 s emulated was over in 3 s of fast pacing): it ends by the swap
        long = spec.model_copy(update={"dwell_s": 1200.0})
        client.must(m.LoadTest(spec_json=long.model_dump_json()))
        uid = str(client.must(m.Start()).data["run_uid"])
        # a hot swap: the next plant connects before the old one leaves (its token has the
        # same key, so the controller knows it by its status's session and re-reads info)
        old = procs.children[-1]
        procs.start(DRIVER, "driver2", env=driver_env(opts))
        doc = runner._wait_end(uid, mark, "the run")
        procs.stop(old)
        # The DAQ stamps accel6 with the plant session of its sensor block and does not
        # reduce a session it has no description of: the first block of the new plant
        # faults the run with the cause (it once ended "measurement invalid" first, when the
        # DAQ read the new plant's channels through the old table).
        assert (doc.exit_status, doc.reason.split(":")[0]) == \
            ("fault", "plant changed since identification"), doc
        follower.wait_for(lambda: [e for e in follower.events_after(mark)
                                   if e.kind == "frf_invalidated"], 30.0, "frf_invalidated")
        st = follower.wait_status({Seq.FAULT, Seq.ABORTED, Seq.IDLE}, mark, 30.0)
        if st.sequencer_state in (Seq.FAULT, Seq.ABORTED):
            client.must(m.Reset())
        runner.wait_ready(60.0)
        reply = client.send(m.Start())
        assert not reply.ok and "plant changed since identification" in reply.error, reply
        follower.close()
