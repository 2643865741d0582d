"""Issue 14, finding 2: a full recordings disk (a 4 MB tmpfs) stops the recording cleanly.

Before: SIGSEGV inside HDF5 after `recording_failed`, and the partial file's tick index read
-1. Now the recording stops with "recording failed: no space left" before a write would
fill the disk (or at the first failed write), the file reads up to its last flush with a
consistent index, the DAQ goes on, and the next run on a freed disk records normally.
Needs root (mount); skipped elsewhere."""

from __future__ import annotations

import contextlib
import gc
import os
import time
from pathlib import Path

from microvib.proto import messages as m
from microvib.proto import runfile as reader
from microvib.proto.codec import Codec
from tests.conftest import SMALL_RECORDING
from tests.daq.fakes import make_service
from tests.daq.test_service_inproc import feed, volts_for

B = 250


def _events(link) -> list[m.Event]:
    codec = Codec(m.Event)
    return [codec.decode(p) for p in link.pubs[link.keys.events("daq")].payloads]


def _run(svc, link, uid: str, k0: int, n_blocks: int, now: float) -> float:
    link.deliver(link.keys.controller_run, Codec(object).encode(m.RunDoc(
        schema=m.SCHEMA_VERSION, kind="start", run_uid=uid, k=k0, test_name="full")))
    for i in range(n_blocks):
        k = k0 + i * B
        feed(svc, link, i, k, volts_for(svc, k))
        if i % 4 == 0:
            now += 1.0
            svc.tick(now_s=now)  # flush_interval elapsed: a flush
    link.deliver(link.keys.controller_run, Codec(object).encode(m.RunDoc(
        schema=m.SCHEMA_VERSION, kind="stop", run_uid=uid, k=k0 + n_blocks * B,
        test_name="full", exit_status="success")))
    now += 10.0
    svc.tick(now_s=now)
    return now


def test_a_full_disk_stops_the_recording_cleanly_and_the_next_run_records(tiny_disk: Path):
    svc, link = make_service(tiny_disk, recording=SMALL_RECORDING)
    now = _run(svc, link, "fills-the-disk", 0, 400, time.monotonic())  # 100 000 ticks
    failed = [e for e in _events(link) if e.kind == "recording_failed"]
    assert len(failed) == 1 and failed[0].message == "recording failed: no space left"
    path = Path(failed[0].data["path"])
    with reader.open_run(path) as f:  # readable up to its last flush, a consistent index
        assert f["run/status"][0]["status"] == b"failed"
        for stream in ("sensors", "accel6"):
            ticks = reader.check_ticks(f, stream)
            assert ticks["ok"] == 1 and ticks["rows"] > 0 and ticks["first"] == 0, ticks
            k, _ = reader.read_stream(f, stream)
            assert (k >= 0).all()
    # the DAQ goes on: accel6 for every sensor block, before and after the failure
    n_accel = len(link.pubs[link.keys.accel6].payloads)
    assert n_accel == 400
    # a freed disk: the next run records normally
    for p in path.parent.glob("*.h5"):
        p.unlink()
    _run(svc, link, "after-freeing", 100 * B * 4, 8, now)
    (summary,) = reader.list_runs(path.parent)
    assert (summary.status, summary.ticks, summary.gaps) == ("success", 8 * B, 0)
    svc.close()


def test_a_write_that_fails_anyway_stops_at_the_first_error(tiny_disk: Path, monkeypatch):
    # Another process fills the disk behind the checks' back: HDF5's write fails (ENOSPC).
    svc, link = make_service(tiny_disk, recording=SMALL_RECORDING)
    monkeypatch.setattr(type(svc.recording), "space_short", lambda self, extra=0: "")
    _run(svc, link, "fails", 0, 400, time.monotonic())
    failed = [e for e in _events(link) if e.kind == "recording_failed"]
    assert len(failed) == 1 and failed[0].message == "recording failed: no space left"
    with reader.open_run(failed[0].data["path"]) as f:
        for stream in ("sensors", "accel6"):
            ticks = reader.check_ticks(f, stream)
            assert ticks["ok"] == 1 and ticks["rows"] > 0, ticks
    assert len(link.pubs[link.keys.accel6].payloads) == 400
    svc.close()


def test_a_stop_that_fails_too_leaves_the_daq_running(tiny_disk: Path, monkeypatch):
    # HDF5's writes fail (the checks fooled) and the space a failure gives back is taken at
    # once: the stop's own flush fails as well, leaving HDF5's objects half closed. Freeing
    # them killed the DAQ (SIGSEGV, found by the chaos suite; this test without the fix: a
    # segmentation fault). The writer is retired, its file left open, and the DAQ goes on;
    # once room is made, the next run records. With HDF5's chunk cache on, the stop's flush
    # has cached chunks to write (without it, the default, rows reach the file as they are
    # written, and that stop succeeds).
    rec = {**SMALL_RECORDING, "reserve_mb": 0.0, "chunk_cache_bytes": 1 << 20}
    (tiny_disk / "ballast").write_bytes(bytes(1_500_000))  # other data on the disk
    svc, link = make_service(tiny_disk, recording=rec)
    retired = len(svc.recording.retired)  # the process's, kept for its life
    monkeypatch.setattr(type(svc.recording), "space_short", lambda self, extra=0: "")
    monkeypatch.setattr(type(svc.recording), "headroom", lambda self: 10**12)

    def grab_the_rest(self) -> None:  # the other process takes whatever is left
        st = os.statvfs(tiny_disk)
        with open(tiny_disk / "grabbed", "wb") as fh, contextlib.suppress(OSError):
            fh.write(bytes(st.f_bavail * st.f_frsize))
    monkeypatch.setattr(type(svc.recording), "_drop_reserve", grab_the_rest)
    now = _run(svc, link, "fails-twice", 0, 400, time.monotonic())
    failed = [e for e in _events(link) if e.kind == "recording_failed"]
    assert len(failed) == 1 and failed[0].message == "recording failed: no space left"
    assert len(svc.recording.retired) == retired + 1, "the stop did not fail: not the case"
    gc.collect()  # what would free a retired writer's objects
    assert len(link.pubs[link.keys.accel6].payloads) == 400
    monkeypatch.undo()
    for p in [tiny_disk / "ballast", tiny_disk / "grabbed"]:  # the operator makes room (the
        p.unlink()  # failed file stays open, its space held, until the DAQ restarts)
    _run(svc, link, "after-freeing", 100 * B * 4, 8, now)
    runs = [s for s in reader.list_runs(Path(failed[0].data["path"]).parent)
            if s.status == "success"]
    assert [(s.ticks, s.gaps) for s in runs] == [(8 * B, 0)]
    svc.close()
    del svc, link
    gc.collect()  # whatever held the service: its retired writer is the process's
