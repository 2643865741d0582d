"""Issue 14, findings 1 and 5 (first part): session identity.

- A restarted controller counts ticks from 0 again. Before, the DAQ copied the old
  session's buffered high-numbered blocks into the new run's file and then dropped every
  real block as a duplicate (0 of its own ticks recorded, "success", no gaps).
- One forged block with k0 near 2^63 emptied the next file's stream (and broke the flush).
- A restarted controller whose wall clock is behind its predecessor's (a lower epoch) was
  refused by the plant for ever.

The DAQ runs in-process on the fake link of tests/daq; the plant's rules are pure."""

from __future__ import annotations

import time
from pathlib import Path

import msgspec
import numpy as np
import pytest

from microvib.driver.rules import TickKeeper
from microvib.proto import messages as m
from microvib.proto import runfile as reader
from microvib.proto.arrays import pack
from microvib.proto.codec import Codec, ProtoError
from tests.daq.fakes import make_service, run_doc
from tests.daq.helpers import sensor_block
from tests.daq.test_service_inproc import volts_for

S = m.SCHEMA_VERSION
B = 250
ENC = Codec(object)
OLD, NEW = 0x1234_5678_9ABC, 0x0FED_CBA9_8765


def _blocks(svc, link, session: int, k_from: int, n: int, seq0: int = 0) -> None:
    for i in range(n):
        k0 = k_from + i * B
        blk = sensor_block(seq0 + i, k0, volts_for(svc, k0))
        link.deliver(link.keys.sensors, ENC.encode(msgspec.structs.replace(
            blk, drive_session=session)))
        link.deliver(link.keys.drive, ENC.encode(m.DriveBlock(
            seq=seq0 + i, epoch=1, k0=k0, n_ticks=B, session=session,
            force_n=pack(np.zeros((B, 6))))))


def test_a_restarted_controllers_first_recording_holds_its_own_ticks(tmp_path: Path):
    svc, link = make_service(tmp_path)
    _blocks(svc, link, OLD, 100_000 * B, 40)  # the old session, far along, then it dies
    link.deliver(link.keys.controller_run, run_doc("start", 2 * B, session=NEW))
    _blocks(svc, link, NEW, 0, 30, seq0=40)   # the new session counts from 0
    link.deliver(link.keys.controller_run, run_doc("stop", 30 * B, exit_status="success",
                                                   session=NEW))
    svc.tick(now_s=time.monotonic() + 5)
    (summary,) = reader.list_runs(tmp_path / "runs")
    assert (summary.status, summary.ticks, summary.gaps) == ("success", 28 * B, 0)
    with reader.open_run(summary.path) as f:
        assert int(f.attrs["session"]) == NEW
        for stream in ("sensors", "accel6", "drive"):
            ticks = reader.check_ticks(f, stream)
            assert ticks == {"rows": 28 * B, "first": 2 * B, "last": 30 * B - 1,
                             "gap_ticks": 0, "ok": 1}, stream


def test_a_forged_k0_near_2_63_is_refused_at_decode_and_the_next_run_records(tmp_path):
    for k0 in (2**63 - 10, 2**64 - 1, -1):
        raw = ENC.encode({"type": "drive", "schema": S, "seq": 0, "epoch": 1, "k0": k0,
                          "n_ticks": B, "force_n": bytes(8 * 6 * B)})
        with pytest.raises(ProtoError):
            Codec(m.DriveBlock).decode(raw)
    svc, link = make_service(tmp_path)
    forged = ENC.encode({"type": "drive", "schema": S, "seq": 0, "epoch": 1, "k0": 2**63 - 10,
                         "n_ticks": B, "force_n": bytes(8 * 6 * B)})
    link.deliver(link.keys.drive, forged)
    # a block within int64 but an hour ahead, in the run's own session: not in the file
    link.deliver(link.keys.controller_run, run_doc("start", 0, session=NEW))
    _blocks(svc, link, NEW, 0, 4)
    link.deliver(link.keys.drive, ENC.encode(m.DriveBlock(
        seq=9, epoch=1, k0=3600 * m.TICK_RATE_HZ, n_ticks=B, session=NEW,
        force_n=pack(np.zeros((B, 6))))))
    _blocks(svc, link, NEW, 4 * B, 4, seq0=4)
    link.deliver(link.keys.controller_run, run_doc("stop", 8 * B, exit_status="success",
                                                   session=NEW))
    svc.tick(now_s=time.monotonic() + 5)
    (summary,) = reader.list_runs(tmp_path / "runs")
    assert summary.status == "success" and summary.ticks == 8 * B
    with reader.open_run(summary.path) as f:
        assert reader.check_ticks(f, "drive") == {"rows": 8 * B, "first": 0,
                                                  "last": 8 * B - 1, "gap_ticks": 0, "ok": 1}
    assert link.decode_errors[link.keys.drive] == 1


def test_a_restarted_controller_with_its_clock_behind_is_followed():
    keeper = TickKeeper()
    assert keeper.on_drive(1_700_000_000_000, 0, session=OLD).action == "resync"
    keeper.advanced(B, True)
    # while its master is present, another session's block is refused (forged or stray)
    assert keeper.on_drive(2**62, 10**9, session=0).action == "stale"
    keeper.master_gone()  # the controller's liveliness token went away: it was restarted
    # the successor's wall clock is 5 s behind: a lower epoch, but another session
    assert keeper.on_drive(1_699_999_995_000, 0, session=NEW).action == "resync"
    keeper.advanced(B, True)
    assert keeper.on_drive(1_699_999_995_000, B, session=NEW).action == "apply"
    keeper.advanced(B, True)
    # the old session's blocks still on the way are stale, whatever their epoch or k0
    for epoch, k0 in ((1_700_000_000_000, B), (1_800_000_000_000, 10**9)):
        assert keeper.on_drive(epoch, k0, session=OLD).action == "stale"
    assert keeper.on_drive(1_699_999_995_000, 2 * B, session=NEW).action == "apply"
