"""The DAQ as a real process over loopback: accel6 per sensor block, garbage, SIGTERM, and
a SIGKILL that leaves a recording readable up to its last flush."""

from __future__ import annotations

import os
import signal
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from microvib.proto import messages as m
from microvib.proto import runfile
from microvib.proto.arrays import pack
from microvib.proto.codec import Codec
from microvib.proto.credentials import role_env
from microvib.proto.settings import link_settings
from microvib.proto.transport import Link
from tests.conftest import Processes, wait_for
from tests.daq.helpers import (
    MG,
    plant_info,
    rigid_motion,
    sensor_block,
    sensor_volts,
    triax_channels,
)

pytestmark = pytest.mark.integration
B = 250
ENC = Codec(object)


class FakeLab:
    """The plant's plant/info queryable and sensor stream, and the controller's drive and run
    documents, from the test process; collects what the DAQ publishes. One session per role
    (the router's access control lets each role put only on its own keys)."""

    def __init__(self, router: str, rig: str) -> None:
        self.link = Link(link_settings("plant", rig, [router]), "plant")
        self.controller = Link(link_settings("controller", rig, [router]), "controller")
        self.observer = Link(link_settings("cli", rig, [router]), "cli")
        keys = self.link.keys
        self.info = plant_info(triax_channels(), rig=rig)
        from microvib.daq.core.channels import ChannelTable
        self.table = ChannelTable.from_channels(self.info.channels)
        self._q = self.link.session.declare_queryable(keys.plant_info, self._on_info)
        self.accel: list[m.Accel6Block] = []
        self.raw_accel: list[bytes] = []
        self.status: list[m.DaqStatus] = []
        self.lock = threading.Lock()
        obs = self.observer
        self._subs = [obs.subscribe(keys.accel6, Codec(m.Accel6Block), self._on_accel),
                      obs.subscribe(keys.daq_status, Codec(m.DaqStatus), self._on_status)]
        self.pub = {"sensors": self.link.publisher(keys.sensors),
                    **{k: self.controller.publisher(getattr(keys, k))
                       for k in ("drive", "controller_run")}}

    def _on_info(self, query) -> None:
        try:
            query.reply(self.link.keys.plant_info, ENC.encode(self.info))
        finally:
            query.drop()

    def _on_accel(self, b: m.Accel6Block) -> None:
        with self.lock:
            self.accel.append(b)
            self.raw_accel.append(b.accel)

    def _on_status(self, s: m.DaqStatus) -> None:
        with self.lock:
            self.status.append(s)

    def n_status(self) -> int:
        with self.lock:
            return len(self.status)

    def send_block(self, i: int) -> None:
        k0 = i * B
        acc, w = rigid_motion(0, B, [(20.0, np.array([3, 0, 0, 0, 0, 0.6]) * [MG, 1, 1, 1, 1,
                                                                            1], [0.0] * 6)])
        volts = sensor_volts(self.table, acc, w)  # whole periods: every block is the same
        self.pub["sensors"].put(ENC.encode(sensor_block(i, k0, volts)))
        self.pub["drive"].put(ENC.encode(m.DriveBlock(seq=i, epoch=1, k0=k0,
                                                      n_ticks=B,
                                                      force_n=pack(np.ones((B, 6))))))

    def run_doc(self, kind: str, k: int, **kw) -> None:
        self.pub["controller_run"].put(ENC.encode(m.RunDoc(
            kind=kind, run_uid="run-abc", k=k, test_name="it", **kw)))

    def close(self) -> None:
        for link in (self.observer, self.controller, self.link):
            link.close()


def start_daq(procs: Processes, router: str, rig: str, tmp_path: Path, lab: FakeLab):
    cfg = tmp_path / "daq.toml"
    cfg.write_text("ui_rate_hz = 10.0\n[recording]\nflush_interval_s = 0.1\n")
    proc = procs.start([sys.executable, "-m", "microvib.daq", "--config", str(cfg),
                        "--connect", router, "--rig-key", rig,
                        "--recordings-dir", str(tmp_path / "runs")], "daq",
                       env=role_env("daq"))
    wait_for(lambda: lab.n_status() > 0 or proc.poll() is not None, 60.0, "DAQ status")
    assert proc.poll() is None, procs.log_text("daq")
    return proc


def wait_recording(lab: FakeLab) -> None:
    """The run file is open (run documents and sensor blocks travel on different keys, so
    their order is only defined by the DAQ having answered)."""
    wait_for(lambda: lab.status and lab.status[-1].recording, 10.0, "recording opened")


def wait_accel(lab: FakeLab, n: int, procs: Processes) -> None:
    wait_for(lambda: len(lab.accel) >= n, 30.0, f"{n} accel6 blocks ({procs.log_text('daq')})")


def test_daq_process_blocks_garbage_and_sigterm(procs: Processes, router: str,
                                                 rig_name: str, tmp_path: Path) -> None:
    lab = FakeLab(router, rig_name)
    try:
        proc = start_daq(procs, router, rig_name, tmp_path, lab)
        good = sensor_block(0, 0, np.zeros((B, 12)))
        fields = {f: getattr(good, f) for f in good.__struct_fields__}
        garbage = [os.urandom(64), ENC.encode(m.SensorBlock(**{**fields, "schema": 7})),
                   ENC.encode(m.SensorBlock(**{**fields, "volts": good.volts[:100]}))]
        for pub in lab.pub.values():
            for g in garbage:
                pub.put(g)
        lab.run_doc("start", 0, metadata={"lines_hz": [20.0]})
        wait_recording(lab)
        for i in range(40):
            lab.send_block(i)
        wait_accel(lab, 40, procs)
        assert [(b.seq, b.k0, b.n_ticks, b.source_seq) for b in lab.accel] == \
            [(i, i * B, B, i) for i in range(40)]
        assert all(b.valid for b in lab.accel)
        assert len(set(lab.raw_accel)) == 1  # the same sensor bytes give the same accel6 bytes
        n0 = lab.n_status()
        keys = lab.link.keys
        wait_for(lambda: lab.n_status() > n0 + 1, 10.0, "fresh status")
        errors = lab.status[-1].decode_errors
        for key in (keys.sensors, keys.drive, keys.controller_run):
            assert errors.get(key) == 3, errors
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
        (run,) = runfile.list_runs(tmp_path / "runs")
        assert run.status == "terminated" and run.ticks == 40 * B
        with runfile.open_run(run.path) as f:
            assert runfile.check_ticks(f, "sensors")["ok"] == 1
    finally:
        lab.close()


def test_sigkill_leaves_the_recording_readable_to_its_last_flush(
        procs: Processes, router: str, rig_name: str, tmp_path: Path) -> None:
    lab = FakeLab(router, rig_name)
    try:
        proc = start_daq(procs, router, rig_name, tmp_path, lab)
        lab.run_doc("start", 0)
        wait_recording(lab)
        n_a = 200
        for i in range(n_a):
            lab.send_block(i)
        wait_accel(lab, n_a, procs)
        n0 = lab.n_status()
        wait_for(lambda: lab.n_status() > n0 + 1, 10.0, "a status after a flush")
        for i in range(n_a, n_a + 400):  # still streaming when the DAQ dies
            lab.send_block(i)
        proc.kill()  # SIGKILL, by pid
        proc.wait(timeout=10)
        path = next((tmp_path / "runs").glob("*.h5"))
        run = runfile.summarize(path)
        assert run.status == "incomplete"
        with runfile.open_run(path) as f:
            for stream in ("sensors", "accel6", "drive"):
                acc = runfile.check_ticks(f, stream)
                assert acc["ok"] == 1 and acc["first"] == 0, (stream, acc)
                assert acc["rows"] >= n_a * B, (stream, acc)  # everything before the flush
            k, accel = runfile.read_stream(f, "accel6")
            assert np.all(np.isfinite(accel)) and len(k) == len(accel)
    finally:
        lab.close()
