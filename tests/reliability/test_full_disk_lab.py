"""Issue 14, finding 2 over the wire: a lab recording onto a 4 MB tmpfs.

Before: the DAQ died of SIGSEGV inside HDF5 after `recording_failed`, the run ended FAULT
"daq lost", the partial file's tick index was all -1. Now the run stops with the reason
"recording failed: no space left", the DAQ stays alive, the file reads up to its last
flush, and the next run on a freed disk records normally."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from microvib.proto import messages as m
from microvib.proto import runfile as reader
from tests.conftest import SMALL_RECORDING, wait_for
from tests.reliability.kit import command, jog, lab_options, running_lab

pytestmark = pytest.mark.integration


def test_a_full_disk_stops_the_run_and_the_daq_lives_on(tmp_path: Path, tiny_disk: Path):
    opts = lab_options(tmp_path, "full", block_ticks=250,
                       env={"MICROVIB_DAQ_RECORDING": json.dumps(SMALL_RECORDING)})
    opts.recordings_dir = str(tiny_disk)
    with running_lab(opts) as (lab, obs):
        obs.wait_op()
        uid = str(jog(lab, 600.0).data["run_uid"])
        stop = wait_for(lambda: [d for d in obs.get("run") if d.kind == "stop"
                                 and d.run_uid == uid], 120, "the run to stop")[0]
        assert stop.reason == "recording failed: no space left", stop
        assert lab.children["daq"].poll() is None, "the DAQ is alive"
        failed = [e for e in obs.get("daq_events") if e.kind == "recording_failed"]
        path = Path(failed[0].data["path"])
        with reader.open_run(path) as f:
            assert f["run/status"][0]["status"] == b"failed"
            for stream in ("sensors", "accel6", "drive"):
                ticks = reader.check_ticks(f, stream)
                assert ticks["ok"] == 1 and ticks["rows"] > 0, (stream, ticks)
        for p in tiny_disk.iterdir():  # the operator frees the disk
            p.unlink()
        obs.wait_state({"ABORTED"}, 30)
        assert command(lab, m.Reset()).ok
        obs.wait_op()
        n_ev = obs.count("daq_events")
        uid2 = str(jog(lab, 1.0, leg=3).data["run_uid"])
        closed = wait_for(lambda: [e for e in obs.since("daq_events", n_ev)
                                   if e.kind == "recording_closed"], 60, "the next recording")
        assert closed[0].data["status"] == "success", closed[0]
        (summary,) = [s for s in reader.list_runs(tiny_disk) if s.run_uid == uid2]
        assert summary.status == "success" and summary.gaps == 0 and summary.ticks >= 5000
