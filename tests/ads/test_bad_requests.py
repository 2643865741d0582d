"""Bad ADS requests over TCP get TwinCAT's error codes (or a closed connection), nothing
moves, and the server goes on serving; a Net ID outside the allow-list is refused.

The server runs in this process on a free loopback port with a fake controller
(tests/ads/helpers.py); tests/ads/test_lab.py repeats the wrong-state cases against the
real controller.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterator

import pytest

from microvib.ads.core import ams
from microvib.ads.core.ams import Cmd, Err
from microvib.ads.core.device import (
    HNDBYNAME,
    INFOBYNAMEEX,
    RELEASEHND,
    SUM_READ,
    VALBYHND,
    VALBYNAME,
)
from microvib.ads.core.symbols import DATA_GROUP
from tests.ads.helpers import RawClient, Running, rd, result_code, running_server, rw, wr


@pytest.fixture(scope="module")
def server() -> Iterator[Running]:
    with running_server() as r:
        yield r


def _offset(r: Running, name: str) -> int:
    sym = r.device.table.find(name)
    assert sym is not None
    return sym.offset


def _handle(c: RawClient, name: str) -> int:
    _, data = c.request(Cmd.READ_WRITE, rw(HNDBYNAME, 0, 4, name.encode() + b"\0"))
    assert result_code(data) == 0
    return int(struct.unpack_from("<I", data, 8)[0])


def _write_handle(name: str, payload: bytes) -> Callable[[RawClient, Running], bytes]:
    def make(c: RawClient, r: Running) -> bytes:
        return c.frame(Cmd.WRITE, wr(VALBYHND, _handle(c, name), payload))
    return make


def _set(name: str, payload: bytes) -> Callable[[RawClient, Running], None]:
    def pre(c: RawClient, r: Running) -> None:
        _, data = c.request(Cmd.WRITE, wr(VALBYHND, _handle(c, name), payload))
        assert result_code(data) == 0
    return pre


def _frame(cmd: int, payload: bytes, **kw: object) -> Callable[[RawClient, Running], bytes]:
    return lambda c, r: c.frame(cmd, payload, **kw)  # type: ignore[arg-type]


def _ro_by_offset(c: RawClient, r: Running) -> bytes:
    return c.frame(Cmd.WRITE, wr(DATA_GROUP, _offset(r, "GVL_State.sIo"), b"OP\0"))


def _garbage(data: bytes) -> Callable[[RawClient, Running], bytes]:
    return lambda c, r: data


def _short_ams(c: RawClient, r: Running) -> bytes:
    raw = bytearray(c.frame(Cmd.READ_STATE, b""))
    struct.pack_into("<I", raw, 6 + 20, 9)  # the AMS header claims 9 data bytes, has 0
    return bytes(raw)


LREAL_NAN = struct.pack("<d", math.nan)
NOTE = "<IIIIII16x"
# (id, optional setup, request builder, expected: ("payload"|"ams", code) or ("closed", 0))
CASES: list[tuple[str, Callable | None, Callable, tuple[str, int]]] = [
    ("handle-of-unknown-symbol", None, _frame(Cmd.READ_WRITE, rw(HNDBYNAME, 0, 4, b"GVL.nope\0")),
     ("payload", Err.SYMBOL_NOT_FOUND)),
    ("info-of-unknown-symbol", None,
     _frame(Cmd.READ_WRITE, rw(INFOBYNAMEEX, 0, 1024, b"MAIN.x\0")),
     ("payload", Err.SYMBOL_NOT_FOUND)),
    ("value-of-unknown-symbol", None, _frame(Cmd.READ_WRITE, rw(VALBYNAME, 0, 4, b"x\0")),
     ("payload", Err.SYMBOL_NOT_FOUND)),
    ("read-unknown-handle", None, _frame(Cmd.READ, rd(VALBYHND, 0xDEAD, 4)),
     ("payload", Err.SYMBOL_NOT_FOUND)),
    ("release-unknown-handle", None,
     _frame(Cmd.WRITE, wr(RELEASEHND, 0, struct.pack("<I", 0xBEEF))),
     ("payload", Err.SYMBOL_NOT_FOUND)),
    ("lreal-wrong-size", None, _write_handle("GVL_Cmd.fRamp_s", b"\0" * 4),
     ("payload", Err.INVALID_SIZE)),
    ("bool-wrong-size", None, _write_handle("GVL_Cmd.bLoad", b"\x01\x00"),
     ("payload", Err.INVALID_SIZE)),
    ("bool-not-0-or-1", None, _write_handle("GVL_Cmd.bStart", b"\x07"),
     ("payload", Err.INVALID_DATA)),
    ("lreal-nan", None, _write_handle("GVL_Cmd.fDwell_s", LREAL_NAN),
     ("payload", Err.INVALID_DATA)),
    ("string-too-long", None, _write_handle("GVL_Cmd.sPreset", b"p" * 80),
     ("payload", Err.INVALID_SIZE)),
    ("write-read-only", None, _write_handle("GVL_State.sSequencer", b"RUNNING\0"),
     ("payload", Err.INVALID_ACCESS)),
    ("write-read-only-by-offset", None, _ro_by_offset, ("payload", Err.INVALID_ACCESS)),
    ("write-between-symbols", None, _frame(Cmd.WRITE, wr(DATA_GROUP, 3, b"\0")),
     ("payload", Err.INVALID_OFFSET)),
    ("read-past-the-image", None, _frame(Cmd.READ, rd(DATA_GROUP, 10**8, 8)),
     ("payload", Err.INVALID_OFFSET)),
    ("read-unknown-group", None, _frame(Cmd.READ, rd(0x1234, 0, 4)), ("payload", Err.INVALID_GRP)),
    ("write-unknown-group", None, _frame(Cmd.WRITE, wr(0x1234, 0, b"\0")),
     ("payload", Err.INVALID_GRP)),
    ("handle-with-short-read", None,
     _frame(Cmd.READ_WRITE, rw(HNDBYNAME, 0, 2, b"GVL_Task.nCycleCount\0")),
     ("payload", Err.INVALID_SIZE)),
    ("sum-of-zero", None, _frame(Cmd.READ_WRITE, rw(SUM_READ, 0, 8, b"")),
     ("payload", Err.INVALID_PARM)),
    ("sum-headers-short", None, _frame(Cmd.READ_WRITE, rw(SUM_READ, 3, 64, b"\0" * 12)),
     ("payload", Err.INVALID_SIZE)),
    ("read-payload-truncated", None, _frame(Cmd.READ, b"\0" * 8), ("payload", Err.INVALID_SIZE)),
    ("notification-client-cycle", None,
     lambda c, r: c.frame(Cmd.ADD_NOTIFICATION, struct.pack(
         NOTE, DATA_GROUP, _offset(r, "GVL_Task.nCycleCount"), 4, 1, 0, 0)),
     ("payload", Err.TRANS_MODE_NOT_SUPP)),
    ("notification-too-long", None,
     lambda c, r: c.frame(Cmd.ADD_NOTIFICATION, struct.pack(
         NOTE, DATA_GROUP, _offset(r, "GVL_Task.nCycleCount"), 400, 4, 0, 0)),
     ("payload", Err.INVALID_SIZE)),
    ("delete-unknown-notification", None,
     _frame(Cmd.DEL_NOTIFICATION, struct.pack("<I", 999)), ("payload", Err.NOTIFY_HND_INVALID)),
    ("write-control", None, _frame(Cmd.WRITE_CONTROL, struct.pack("<HHI", 6, 0, 0)),
     ("payload", Err.SRV_NOT_SUPP)),
    ("unknown-command-id", None, _frame(77, b""), ("ams", Err.SRV_NOT_SUPP)),
    ("wrong-ads-port", None, _frame(Cmd.READ_STATE, b"", port=852), ("ams", Err.PORT_NOT_FOUND)),
    ("wrong-target-net-id", None,
     _frame(Cmd.READ_STATE, b"", target=ams.net_id_bytes("9.9.9.9.1.1")), ("ams", 0x7)),
    ("start-with-nothing-loaded", None, _write_handle("GVL_Cmd.bStart", b"\x01"),
     ("payload", Err.INVALID_STATE)),
    ("stop-when-idle", None, _write_handle("GVL_Cmd.bStop", b"\x01"),
     ("payload", Err.INVALID_STATE)),
    ("load-unknown-preset", _set("GVL_Cmd.sPreset", b"paper-table99\0"),
     _write_handle("GVL_Cmd.bLoad", b"\x01"), ("payload", Err.INVALID_DATA)),
    ("identify-unknown-method", _set("GVL_Cmd.sIdentMethod", b"guess\0"),
     _write_handle("GVL_Cmd.bIdentify", b"\x01"), ("payload", Err.INVALID_DATA)),
    ("garbage-bytes", None, _garbage(b"GET / HTTP/1.1\r\n\r\n"), ("closed", 0)),
    ("tcp-length-huge", None, _garbage(struct.pack("<HI", 0, 2**31)), ("closed", 0)),
    ("tcp-length-below-header", None, _garbage(struct.pack("<HI", 0, 10) + b"\0" * 10),
     ("closed", 0)),
    ("ams-length-disagrees", None, _short_ams, ("closed", 0)),
]


@pytest.mark.parametrize("name,setup,build,expect", CASES, ids=[c[0] for c in CASES])
def test_bad_request(server: Running, name: str, setup: Callable | None, build: Callable,
                     expect: tuple[str, int]) -> None:
    sent_before = len(server.controller.sent)
    c = RawClient(server.port)
    try:
        if setup is not None:
            setup(c, server)
        c.send_raw(build(c, server))
        kind, code = expect
        if kind == "closed":
            assert c.closed(), f"{name}: the connection stayed open"
        else:
            hdr, data = c.recv_packet()
            got = hdr.error if kind == "ams" else result_code(data)
            assert got == code, f"{name}: got {got:#x}, expected {code:#x}"
    finally:
        c.close()
    if name not in ("start-with-nothing-loaded", "stop-when-idle"):
        assert len(server.controller.sent) == sent_before  # refused before the controller
    assert server.controller.state == "IDLE" and not server.controller.loaded  # nothing moved
    assert server.server.counters["errors"] == 0
    ok = RawClient(server.port)  # and it goes on serving
    try:
        hdr, data = ok.request(Cmd.READ_STATE, b"")
        assert (result_code(data), struct.unpack_from("<H", data, 4)[0]) == (0, 5)
    finally:
        ok.close()


def test_there_are_at_least_twenty_bad_requests() -> None:
    assert len(CASES) >= 20


def test_a_net_id_outside_the_allow_list_is_refused(server: Running) -> None:
    stranger = RawClient(server.port, source="10.20.30.40.1.1")
    try:
        stranger.send_raw(stranger.frame(Cmd.READ_STATE, b""))
        assert stranger.closed()
    finally:
        stranger.close()
    assert server.server.counters["refused_net_ids"] >= 1
