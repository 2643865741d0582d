"""The recording's flush, and a finished run's close, are written outside the DAQ's lock:
the sensor path goes on while HDF5 writes (it waits only when it has to write to the file
itself), and the file keeps every row in tick order either way."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose

from microvib.daq.shell.runfile_writer import RunFileWriter, _Rows
from microvib.proto import messages as m
from microvib.proto import runfile
from microvib.proto.arrays import pack
from tests.conftest import SMALL_RECORDING
from tests.daq.fakes import make_service, run_doc
from tests.daq.test_service_inproc import ENC, B, accel_blocks, feed, volts_for

WAIT_S = 30.0  # bounds a wait that only a broken lock order would reach


def _block(svc, link, i: int) -> None:
    feed(svc, link, i, i * B, volts_for(svc, i * B))
    link.deliver(link.keys.drive, ENC.encode(m.DriveBlock(
        seq=i, epoch=1, k0=i * B, n_ticks=B, force_n=pack(np.full((B, 6), float(i))))))


def _held(monkeypatch, method: str) -> tuple[threading.Event, threading.Event]:
    """RunFileWriter.<method> waits for `release` once it has begun (`begun`)."""
    begun, release = threading.Event(), threading.Event()
    call = getattr(RunFileWriter, method)

    def held(self, *args, **kwargs):
        begun.set()
        assert release.wait(WAIT_S)
        return call(self, *args, **kwargs)
    monkeypatch.setattr(RunFileWriter, method, held)
    return begun, release


def _tick_while_feeding(svc, link, now_s: float, held: tuple[threading.Event, threading.Event],
                        blocks: range, while_held: Callable[[threading.Thread,
                                                             threading.Event], None]) -> None:
    """tick() on a thread until its held HDF5 call has begun; then `blocks` fed on another
    thread and `while_held(feeder, fed)` checked before the call is released; both threads
    end (joins bounded)."""
    begun, release = held
    ticker = threading.Thread(target=svc.tick, kwargs={"now_s": now_s})
    fed = threading.Event()

    def feed() -> None:
        for i in blocks:
            _block(svc, link, i)
        fed.set()
    feeder = threading.Thread(target=feed)
    ticker.start()
    try:
        assert begun.wait(WAIT_S)
        feeder.start()
        while_held(feeder, fed)
    finally:
        release.set()
        ticker.join(WAIT_S)
        if feeder.ident is not None:
            feeder.join(WAIT_S)
    assert fed.is_set() and not ticker.is_alive()


def _check_file(svc, link, tmp_path: Path, n_blocks: int, now: float) -> None:
    link.deliver(link.keys.controller_run, run_doc("stop", n_blocks * B,
                                                   exit_status="success"))
    svc.tick(now_s=now + 10)
    (summary,) = runfile.list_runs(tmp_path / "runs")
    assert (summary.status, summary.ticks, summary.gaps) == ("success", n_blocks * B, 0)
    with runfile.open_run(summary.path) as f:
        for stream in ("sensors", "accel6", "drive"):
            assert runfile.check_ticks(f, stream)["ok"] == 1
        k, x = runfile.read_stream(f, "sensors")
        assert (k == np.arange(n_blocks * B)).all()
        assert_allclose(x[-B:], volts_for(svc, (n_blocks - 1) * B))
        _, force = runfile.read_stream(f, "drive")
        assert (force[::B, 0] == np.arange(n_blocks)).all()


def test_sensor_blocks_are_reduced_while_a_flush_writes(tmp_path: Path, monkeypatch):
    svc, link = make_service(tmp_path)
    link.deliver(link.keys.controller_run, run_doc("start", 0))
    for i in range(4):
        _block(svc, link, i)
    now = time.monotonic()

    def reduced(feeder: threading.Thread, fed: threading.Event) -> None:
        # before: these blocks waited on the lock the flush held
        assert fed.wait(WAIT_S), "the sensor path waited for the flush"
        assert len(accel_blocks(link)) == 8
    _tick_while_feeding(svc, link, now + 1, _held(monkeypatch, "write_staged"), range(4, 8),
                        reduced)
    _check_file(svc, link, tmp_path, 8, now + 1)
    svc.close()


def test_a_block_that_must_write_waits_for_the_flush_and_keeps_the_order(
        tmp_path: Path, monkeypatch):
    # 2500-tick buffers: the 11th block of the stream writes to the file itself. It does so
    # after the staged rows, which precede it.
    svc, link = make_service(tmp_path, recording=SMALL_RECORDING)
    link.deliver(link.keys.controller_run, run_doc("start", 0))
    for i in range(6):
        _block(svc, link, i)
    held = _held(monkeypatch, "write_staged")
    writing = threading.Event()  # the feeder has come to write rows itself
    write = _Rows._write_whole_chunks

    def noted(self):
        if threading.current_thread() is not threading.main_thread():
            writing.set()  # the ticker only writes through write_staged
        write(self)
    monkeypatch.setattr(_Rows, "_write_whole_chunks", noted)
    now = time.monotonic()

    def waits(feeder: threading.Thread, fed: threading.Event) -> None:
        assert writing.wait(WAIT_S)
        assert not fed.is_set()  # it waits for the staged rows to be written first
    _tick_while_feeding(svc, link, now + 1, held, range(6, 20), waits)
    _check_file(svc, link, tmp_path, 20, now + 1)
    svc.close()


def test_sensor_blocks_are_reduced_while_a_finished_run_closes(tmp_path: Path, monkeypatch):
    # A run's close reopens its file to stamp the status: ~10 ms that the lock had held at
    # the end of every realtime run.
    svc, link = make_service(tmp_path)
    link.deliver(link.keys.controller_run, run_doc("start", 0))
    for i in range(8):
        _block(svc, link, i)
    link.deliver(link.keys.controller_run, run_doc("stop", 8 * B, exit_status="success"))

    def reduced(feeder: threading.Thread, fed: threading.Event) -> None:
        # after the run: reduced, not recorded
        assert fed.wait(WAIT_S), "the sensor path waited for the close"
        assert len(accel_blocks(link)) == 12
    _tick_while_feeding(svc, link, time.monotonic() + 10, _held(monkeypatch, "close"),
                        range(8, 12), reduced)
    (summary,) = runfile.list_runs(tmp_path / "runs")
    assert (summary.status, summary.ticks, summary.gaps) == ("success", 8 * B, 0)
    svc.close()
