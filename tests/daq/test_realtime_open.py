"""A realtime DAQ makes a run's file outside its lock (100-300 ms on a loaded host, more
than the controller's 100 ms feedback watchdog): the sensor path goes on meanwhile, and
the blocks that arrive while the file is made are recorded from the run's start tick, as
though it had been open all along."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from numpy.testing import assert_array_equal

from microvib.daq.shell import recording as rec_mod
from microvib.daq.shell.service import DaqService
from microvib.daq.shell.settings import DaqSettings
from microvib.proto import messages as m
from microvib.proto import runfile
from microvib.proto.codec import Codec
from tests.daq.fakes import FakeLink, run_doc
from tests.daq.helpers import plant_info, triax_channels

B = 10
ENC = Codec(object)


def test_blocks_arriving_while_the_file_is_made_are_recorded(tmp_path: Path,
                                                               monkeypatch) -> None:
    link = FakeLink()
    info = plant_info(triax_channels())
    c = len(info.channels)
    svc = DaqService(link, DaqSettings(recordings_dir=str(tmp_path / "runs")),  # type: ignore[arg-type]
                     info)
    svc.start()
    seq = iter(range(10_000))

    def blocks(k_from: int, k_to: int) -> None:
        for k0 in range(k_from, k_to, B):
            n = next(seq)
            link.deliver(link.keys.drive, ENC.encode(m.DriveBlock.of(
                seq=n, epoch=1, k0=k0, force_n=np.zeros((B, 6)), realtime=True)))
            volts = np.full((B, c), 1e-3 * (k0 // B % 7))
            link.deliver(link.keys.sensors, ENC.encode(m.SensorBlock.of(seq=n, k0=k0,
                                                                        volts=volts)))

    blocks(0, 500)
    made_outside_the_lock: list[bool] = []
    prepare = rec_mod.Recording.prepare

    def slow_prepare(self, doc, matrix_v, cond):  # type: ignore[no-untyped-def]
        # the sensor path is not held: it takes the lock at once, and 300 ms of blocks
        # (1500 ticks, 150 blocks: more than the 64 a short history kept) come meanwhile
        made_outside_the_lock.append(svc.lock.acquire(blocking=False))
        svc.lock.release()
        blocks(500, 2000)
        return prepare(self, doc, matrix_v, cond)

    monkeypatch.setattr(rec_mod.Recording, "prepare", slow_prepare)
    link.deliver(link.keys.controller_run, run_doc("start", 400))
    assert made_outside_the_lock == [True]
    blocks(2000, 2800)
    link.deliver(link.keys.controller_run, run_doc("stop", 2800, exit_status="success"))
    blocks(2800, 3100)
    svc.tick(now_s=time.monotonic() + 5)
    (summary,) = runfile.list_runs(tmp_path / "runs")
    assert summary.status == "success"
    with runfile.open_run(summary.path) as f:
        for stream in ("sensors", "accel6", "drive"):
            k, _ = runfile.read_stream(f, stream)
            assert_array_equal(k, np.arange(400, 2800)), stream
        _, volts = runfile.read_stream(f, "sensors")
    assert_array_equal(volts[:, 0], 1e-3 * (np.arange(400, 2800) // B % 7))
