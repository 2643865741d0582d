"""The ADS device without I/O: requests in, answers out (services/ads/core/device.py,
handshake.py, image.py)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from microvib.ads.core import ams, image
from microvib.ads.core.ams import Cmd, Err
from microvib.ads.core.device import (
    HNDBYNAME,
    INFOBYNAMEEX,
    RELEASEHND,
    SUM_READ,
    SUM_READWRITE,
    SUM_WRITE,
    UPLOADINFO2,
    VALBYHND,
    Device,
    Identity,
    Pending,
    Session,
)
from microvib.ads.core.symbols import DATA_GROUP
from microvib.ads.core.table import build_table
from microvib.proto import messages as m
from microvib.proto.testspec import load_tests
from tests.ads.helpers import rd, rw, status, wr

NET = ams.net_id_bytes("127.0.0.1.1.1")
CLIENT = (ams.net_id_bytes("127.0.0.1.1.1"), 30000)


def _device(alive_at: float | None = 0.0) -> Device:
    dev = Device(Identity(NET), build_table(), load_tests)
    if alive_at is not None:
        image.apply_status(dev.table, status())
        dev.status_at_s = alive_at
    return dev


def _ask(session: Session, cmd: int, data: bytes, now_s: float = 0.5, port: int = 851
         ) -> tuple[ams.AmsHeader, bytes] | Pending:
    packet = ams.encode_packet((NET, port), CLIENT, cmd, ams.FLAG_REQUEST, data, 1)
    hdr, payload = ams.parse_header(packet[6:])
    out = session.handle(hdr, payload, now_s)
    if isinstance(out, Pending):
        return out
    assert out is not None
    return ams.parse_header(out[6:])


def _code(answer: object) -> int:
    assert isinstance(answer, tuple)
    return struct.unpack_from("<I", answer[1])[0]


def _handle(session: Session, name: str) -> int:
    answer = _ask(session, Cmd.READ_WRITE, rw(HNDBYNAME, 0, 4, name.encode() + b"\0"))
    assert _code(answer) == 0
    return struct.unpack_from("<I", answer[1], 8)[0]  # type: ignore[index]


def test_read_state_follows_the_runtime() -> None:
    dev = _device(alive_at=None)
    s = Session(dev)

    def state(now: float) -> int:
        return struct.unpack_from("<IH", _ask(s, Cmd.READ_STATE, b"", now)[1])[1]  # type: ignore[index]

    assert state(0.0) == ams.AdsState.CONFIG  # no controller status yet
    image.apply_status(dev.table, status(runtime="RUN"))
    dev.status_at_s = 0.0
    assert state(0.5) == ams.AdsState.RUN
    image.apply_status(dev.table, status(runtime="STOP"))
    assert state(0.5) == ams.AdsState.STOP
    image.apply_status(dev.table, status(runtime="CONFIG"))
    assert state(0.5) == ams.AdsState.CONFIG
    image.apply_status(dev.table, status(runtime="RUN"))
    assert state(10.0) == ams.AdsState.STOP  # the controller went quiet


def test_read_and_write_by_handle_and_release() -> None:
    s = Session(_device())
    h = _handle(s, "GVL_Cmd.nLines")
    assert _code(_ask(s, Cmd.WRITE, wr(VALBYHND, h, b"\x03\x00"))) == 0
    answer = _ask(s, Cmd.READ, rd(VALBYHND, h, 2))
    assert answer[1][8:] == b"\x03\x00"  # type: ignore[index]
    assert _code(_ask(s, Cmd.WRITE, wr(RELEASEHND, 0, struct.pack("<I", h)))) == 0
    assert _code(_ask(s, Cmd.READ, rd(VALBYHND, h, 2))) == Err.SYMBOL_NOT_FOUND


def test_symbol_info_and_upload_info() -> None:
    s = Session(_device())
    answer = _ask(s, Cmd.READ_WRITE, rw(INFOBYNAMEEX, 0, 1024, b"GVL_Task.nCycleCount\0"))
    assert _code(answer) == 0 and b"UDINT" in answer[1]  # type: ignore[index]
    info = _ask(s, Cmd.READ, rd(UPLOADINFO2, 0, 24))
    n_symbols = struct.unpack_from("<I", info[1], 8)[0]  # type: ignore[index]
    assert n_symbols == len(s.device.table.symbols)


def test_sum_read_write_and_read_write() -> None:
    dev = _device()
    s = Session(dev)
    tick, lines = dev.table.find("GVL_State.nTick"), dev.table.find("GVL_Cmd.nLines")
    assert tick is not None and lines is not None
    reqs = struct.pack("<III", DATA_GROUP, tick.offset, 8) + struct.pack("<III", 0x1234, 0, 4)
    answer = _ask(s, Cmd.READ_WRITE, rw(SUM_READ, 2, 2 * 4 + 12, reqs))
    errs = struct.unpack_from("<II", answer[1], 8)  # type: ignore[index]
    assert errs == (0, Err.INVALID_GRP)
    body = struct.pack("<III", DATA_GROUP, lines.offset, 2) + \
        struct.pack("<III", DATA_GROUP, tick.offset, 8) + b"\x05\x00" + b"\0" * 8
    answer = _ask(s, Cmd.READ_WRITE, rw(SUM_WRITE, 2, 8, body))
    assert struct.unpack_from("<II", answer[1], 8) == (0, Err.INVALID_ACCESS)  # type: ignore[index]
    assert dev.table.get("GVL_Cmd.nLines") == 5
    name = b"GVL_Cmd.nLines\0"
    body = struct.pack("<IIII", HNDBYNAME, 0, 4, len(name)) + name
    answer = _ask(s, Cmd.READ_WRITE, rw(SUM_READWRITE, 1, 12, body))
    err, length = struct.unpack_from("<II", answer[1], 8)  # type: ignore[index]
    assert (err, length) == (0, 4)


def test_notifications_on_change_and_cyclic() -> None:
    dev = _device()
    s = Session(dev)
    sym = dev.table.find("GVL_Task.nCycleCount")
    assert sym is not None
    for mode, cycle in ((4, 0), (3, 1_000_000)):  # on change; cyclic every 100 ms
        note = struct.pack("<IIIIII16x", DATA_GROUP, sym.offset, 4, mode, 0, cycle)
        assert _code(_ask(s, Cmd.ADD_NOTIFICATION, note)) == 0
    first = s.due(1.0)
    assert sorted(h for h, _ in first[(CLIENT, (NET, 851))]) == [1, 2]  # both: first value
    assert s.due(1.02) == {}  # nothing changed, the cyclic one not due yet
    image.apply_status(dev.table, status(cycles=7))
    samples = s.due(1.04)[(CLIENT, (NET, 851))]
    assert samples == [(1, struct.pack("<I", 7))]
    assert [h for h, _ in s.due(1.2)[(CLIENT, (NET, 851))]] == [2]  # cyclic, unchanged
    assert _code(_ask(s, Cmd.DEL_NOTIFICATION, struct.pack("<I", 1))) == 0
    assert _code(_ask(s, Cmd.DEL_NOTIFICATION, struct.pack("<I", 1))) == Err.NOTIFY_HND_INVALID


def test_a_rising_edge_is_a_command_answered_with_the_verdict() -> None:
    dev = _device()
    s = Session(dev)
    h = _handle(s, "GVL_Cmd.sPreset")
    assert _code(_ask(s, Cmd.WRITE, wr(VALBYHND, h, b"paper-table5\0"))) == 0
    bit = _handle(s, "GVL_Cmd.bLoad")
    p = _ask(s, Cmd.WRITE, wr(VALBYHND, bit, b"\x01"))
    assert isinstance(p, Pending) and isinstance(p.command, m.LoadTest)
    assert p.spec is not None and p.spec.name == "table5"
    ok = s.complete(p, m.CmdReply(ok=True))
    assert struct.unpack_from("<I", ams.parse_header(ok[6:])[1])[0] == 0
    assert dev.table.get("GVL_Cmd.bLoad") is True and dev.table.get("GVL_Test.nLines") == 3
    # TRUE over TRUE fires nothing; FALSE re-arms
    assert _code(_ask(s, Cmd.WRITE, wr(VALBYHND, bit, b"\x01"))) == 0
    assert _code(_ask(s, Cmd.WRITE, wr(VALBYHND, bit, b"\x00"))) == 0
    start = _handle(s, "GVL_Cmd.bStart")
    p = _ask(s, Cmd.WRITE, wr(VALBYHND, start, b"\x01"))
    assert isinstance(p, Pending)
    no = s.complete(p, m.CmdReply(ok=False, error="sequencer RUNNING: no"))
    assert struct.unpack_from("<I", ams.parse_header(no[6:])[1])[0] == Err.INVALID_STATE
    assert dev.table.get("GVL_Cmd.bStart") is False  # refused: nothing changed
    assert dev.table.get("GVL_Cmd.sLastCmdError") == "sequencer RUNNING: no"


@pytest.mark.parametrize("setup,code", [
    ({"GVL_Cmd.sPreset": "no-such-preset"}, Err.INVALID_DATA),
    ({"GVL_Cmd.nLines": 0}, Err.INVALID_DATA),
    ({"GVL_Cmd.nLines": 1, "GVL_Cmd.aFreq_Hz": [-5.0]}, Err.INVALID_DATA),
])
def test_bad_inputs_send_nothing(setup: dict, code: int) -> None:
    dev = _device()
    for name, value in setup.items():
        dev.table.set(name, value)
    s = Session(dev)
    answer = _ask(s, Cmd.WRITE, wr(VALBYHND, _handle(s, "GVL_Cmd.bLoad"), b"\x01"))
    assert _code(answer) == code
    assert dev.table.get("GVL_Cmd.bLoad") is False


def test_without_a_controller_an_edge_is_not_ready() -> None:
    s = Session(_device(alive_at=None))
    answer = _ask(s, Cmd.WRITE, wr(VALBYHND, _handle(s, "GVL_Cmd.bReset"), b"\x01"))
    assert _code(answer) == Err.NOT_READY


def test_a_test_written_as_fields_becomes_a_spec() -> None:
    dev = _device()
    t = dev.table
    t.set("GVL_Cmd.sName", "mine")
    t.set("GVL_Cmd.nLines", 1)
    t.set("GVL_Cmd.aFreq_Hz", [20.0])
    t.set("GVL_Cmd.aTarget", [1.0, 0, 0, 0, 0, 2.0])
    t.set("GVL_Cmd.fDwell_s", 3.0)
    s = Session(dev)
    p = _ask(s, Cmd.WRITE, wr(VALBYHND, _handle(s, "GVL_Cmd.bLoad"), b"\x01"))
    assert isinstance(p, Pending) and p.spec is not None
    assert (p.spec.name, p.spec.dwell_s, p.spec.lines[0].x_mg, p.spec.lines[0].rz_mrad_s2) == \
        ("mine", 3.0, 1.0, 2.0)


def test_results_and_frf_land_in_their_arrays() -> None:
    table = build_table()
    lines = [m.LineResult(axis=a, freq_hz=f, target=1.0, actual=1.0 + i, phase_rad=0.0,
                          error_pct=0.5, offaxis_pct=0.0, status="pass" if a != "z" else "alarm")
             for f in (20.0, 150.0) for i, a in enumerate(m.AXES)]
    image.apply_results(table, m.ResultsMsg(run_uid="u", test_name="t", k=0,
                                            iteration=0, lines=lines, status="alarm"))
    actual = np.array(table.get("GVL_Result.aActual")).reshape(16, 6)
    assert actual[1, 5] == 6.0 and actual[2, 0] == 0.0
    st = np.array(table.get("GVL_Result.aStatus")).reshape(16, 6)
    assert st[0, 2] == 2 and st[0, 0] == 0 and st[2, 0] == -1
    assert table.get("GVL_Result.nLines") == 2 and table.get("GVL_Result.nCount") == 1
    h = np.arange(2 * 36, dtype="<f8")
    image.apply_frf(table, m.FrfMsg(run_uid="u", method="stepped",
                                    freqs_hz=[20.0, 30.0], h_re=h.tobytes(),
                                    h_im=(-h).tobytes(), cond=np.ones(2).tobytes()))
    assert table.get("GVL_Frf.aRe")[:72] == h.tolist()
    assert table.get("GVL_Frf.nFreqs") == 2
