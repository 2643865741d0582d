"""A swapped plant (issue 15): the DAQ reduces only the blocks of the plant session whose
description it holds. Another session's blocks are published invalid, stamped with their
session (the controller faults the run on the first of them), never recorded, and that
session is asked for its description once; once described, its blocks are reduced and the
predecessor's are not."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from microvib.daq.shell.service import DaqService
from microvib.daq.shell.settings import DaqSettings
from microvib.proto import messages as m
from microvib.proto.codec import Codec
from tests.daq.fakes import FakeLink
from tests.daq.helpers import plant_info, triax_channels

B = 50
ENC, DEC = Codec(object), Codec(m.Accel6Block)


def _block(seq: int, session: str, table_rows: int) -> m.SensorBlock:
    volts = np.random.default_rng(seq).normal(scale=1e-3, size=(B, table_rows))
    return m.SensorBlock.of(seq=seq, k0=seq * B, volts=volts, plant_session=session)


def test_blocks_of_an_undescribed_plant_session_are_not_reduced(tmp_path: Path) -> None:
    link = FakeLink()
    info = plant_info(triax_channels())
    svc = DaqService(link, DaqSettings(recordings_dir=str(tmp_path / "runs")),  # type: ignore[arg-type]
                     info, plant_session="aa")
    asked: list[str] = []  # the re-read, called in a thread of its own
    svc._refetch_plant_info = asked.append  # type: ignore[method-assign]
    svc.start()
    c = len(info.channels)
    accel = link.pubs[link.keys.accel6]

    def sent(blk: m.SensorBlock) -> m.Accel6Block:
        n = accel.count
        link.deliver(link.keys.sensors, ENC.encode(blk))
        assert accel.count == n + 1, "one accel6 block per sensor block"
        return DEC.decode(accel.last)

    first = sent(_block(0, "aa", c))
    assert first.valid and first.plant_session == "aa" and np.any(first.accel_array())
    for seq in (1, 2):
        other = sent(_block(seq, "bb", c))
        assert not other.valid and other.plant_session == "bb"
        assert not np.any(other.accel_array())
    for _ in range(100):  # bounded: the thread that asks has started
        if asked:
            break
        threading.Event().wait(0.01)
    assert asked == ["bb"], "the new session is asked for its description once"
    assert svc.other_plant_blocks == 2 and svc.k_now == B, "nor does it move the DAQ's tick"
    svc.reconfigure(info, "bb")  # it described itself: its blocks count from now on
    assert sent(_block(3, "bb", c)).valid
    old = sent(_block(4, "aa", c))
    assert not old.valid and old.plant_session == "aa" and asked == ["bb"]
    loop = svc._status().loop  # the sensor handler's statistics: the reduced blocks only
    assert loop is not None and loop.cycle_count == 2 and loop.max_exec_us > 0


def test_a_stray_block_of_no_session_far_ahead_is_not_reduced(tmp_path: Path) -> None:
    """The chaos suite's forged sensor block (drive session 0, k0 10^6 s ahead) reset the
    DAQ's clock; it is counted as bad data now, and the session followed goes on."""
    link = FakeLink()
    info = plant_info(triax_channels())
    svc = DaqService(link, DaqSettings(recordings_dir=str(tmp_path / "runs")),  # type: ignore[arg-type]
                     info)
    svc.start()
    c = len(info.channels)
    accel = link.pubs[link.keys.accel6]

    def send(k0: int, session: int) -> None:
        volts = np.random.default_rng(k0).normal(scale=1e-3, size=(B, c))
        link.deliver(link.keys.sensors, ENC.encode(m.SensorBlock.of(
            seq=k0 // B, k0=k0, volts=volts, drive_session=session)))

    send(0, 7)
    send(B, 7)
    n = accel.count
    send(10**6 * 5000, 0)  # forged: no session, far ahead
    send(10**6 * 5000, 99)  # another session, but not near its start
    assert accel.count == n and svc.k_now == 2 * B
    assert link.decode_errors[link.keys.sensors] == 2
    send(2 * B, 7)
    assert accel.count == n + 1 and DEC.decode(accel.last).valid and svc.k_now == 3 * B
    send(0, 8)  # a restarted controller (from tick 0) is followed
    assert accel.count == n + 2 and svc.k_now == B
