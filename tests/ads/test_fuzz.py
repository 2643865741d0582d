"""Fuzzed AMS frames crash nothing: seeded mutations of valid requests and plain garbage,
first into the pure device (20,000), then over TCP into the running server (5,000)."""

from __future__ import annotations

import random
import struct

from microvib.ads.core import ams
from microvib.ads.core.ams import Cmd
from microvib.ads.core.device import Device, Identity, Pending, Session
from microvib.ads.core.table import build_table
from microvib.proto import messages as m
from microvib.proto.testspec import load_tests
from tests.ads.helpers import CLIENT_NET_ID, SERVER_NET_ID, RawClient, running_server, status

GROUPS = (0x4040, 0xF003, 0xF004, 0xF005, 0xF006, 0xF009, 0xF00B, 0xF00C, 0xF00F, 0xF080,
          0xF081, 0xF082, 0x1234)
NAMES = (b"GVL_Cmd.bLoad", b"GVL_Cmd.sPreset", b"GVL_Task.nCycleCount", b"GVL_Result.aActual",
         b"GVL_Cmd.nLines", b"nope")


def _payload(rng: random.Random, cmd: int) -> bytes:
    """A plausible payload for cmd, with random fields."""
    group = rng.choice(GROUPS)
    offset = rng.choice((0, 1, 8, 0x1000, rng.randrange(2**32)))
    length = rng.choice((0, 1, 2, 4, 8, 64, 768, rng.randrange(2**20)))
    body = rng.choice(NAMES) + b"\0" if rng.random() < 0.5 else rng.randbytes(rng.randrange(40))
    match cmd:
        case Cmd.READ:
            return struct.pack("<III", group, offset, length)
        case Cmd.WRITE:
            return struct.pack("<III", group, offset, len(body)) + body
        case Cmd.READ_WRITE:
            if group in (0xF080, 0xF081, 0xF082):
                n = rng.randrange(0, 6)
                body = b"".join(struct.pack("<III", rng.choice(GROUPS), rng.randrange(4096),
                                            rng.choice((1, 4, 8, 2**19))) for _ in range(n))
                offset = rng.choice((n, n + 1, 0))
            return struct.pack("<IIII", group, offset, length, len(body)) + body
        case Cmd.ADD_NOTIFICATION:
            return struct.pack("<IIIIII16x", group, offset, length, rng.randrange(8),
                               rng.randrange(2**32), rng.randrange(2**32))
        case Cmd.DEL_NOTIFICATION:
            return struct.pack("<I", rng.randrange(8))
        case Cmd.WRITE_CONTROL:
            return struct.pack("<HHI", rng.randrange(20), 0, 0)
    return rng.randbytes(rng.randrange(16))


def _frame(rng: random.Random, invoke: int) -> bytes:
    """A valid-looking frame, then (sometimes) bytes flipped, cut or added."""
    cmd = rng.choice((*range(0, 11), 255, 0xFFFF))
    source = ams.net_id_bytes(CLIENT_NET_ID)
    target = ams.net_id_bytes(SERVER_NET_ID) if rng.random() < 0.9 else rng.randbytes(6)
    port = 851 if rng.random() < 0.9 else rng.randrange(65536)
    data = _payload(rng, cmd)
    if rng.random() < 0.3:  # flip payload bytes, keeping the frame's lengths right
        data = bytearray(data)
        for _ in range(rng.randrange(1, 4)):
            if data:
                data[rng.randrange(len(data))] = rng.randrange(256)
        data = bytes(data)
    raw = ams.encode_packet((target, port), (source, 30000), cmd,
                            rng.choice((4, 4, 4, 5, 0, 0xFFFF)), data, invoke)
    r = rng.random()
    if r < 0.08:  # broken framing: the connection closes
        raw = bytearray(raw)
        raw[rng.randrange(len(raw))] = rng.randrange(256)
        return bytes(raw)
    if r < 0.1:
        return rng.randbytes(rng.randrange(1, 80))
    return raw


def test_twenty_thousand_frames_into_the_device_raise_nothing() -> None:
    rng = random.Random(16)
    dev = Device(Identity(ams.net_id_bytes(SERVER_NET_ID)), build_table(), load_tests)
    dev.status_at_s = 0.0
    session = Session(dev)
    answered = 0
    for i in range(20_000):
        raw = _frame(rng, i)
        try:
            packets = ams.FrameReader().feed(raw)
            parsed = [ams.parse_header(p) for p in packets]
        except ams.FrameError:
            continue
        for hdr, data in parsed:
            out = session.handle(hdr, data, 0.5)
            if isinstance(out, Pending):
                out = session.complete(out, m.CmdReply(ok=rng.random() < 0.5,
                                                       error="fuzz"))
            answered += out is not None
        session.due(i * 0.01)
    assert answered > 10_000


def test_five_thousand_frames_over_tcp_crash_nothing() -> None:
    rng = random.Random(1652)
    with running_server() as r:
        sent = closed = stalled = 0
        client = RawClient(r.port, timeout_s=0.3)
        try:
            while sent < 5_000:
                # each fuzzed frame, then a ReadState that must be answered (or the
                # connection closed): every frame is handled before the next one
                try:
                    client.send_raw(_frame(rng, sent) + client.frame(Cmd.READ_STATE, b""))
                    sent += 1
                    probe = client.invoke
                    while client.recv_packet()[0].invoke_id != probe:
                        pass
                    continue
                except TimeoutError:  # a frame whose length swallowed the probe
                    stalled += 1
                except (ConnectionError, OSError, ams.FrameError):
                    closed += 1
                client.close()
                client = RawClient(r.port, timeout_s=0.3)
        finally:
            client.close()
        r.feed_status(status())  # the fuzzing outlasted the fake controller's status
        probe = RawClient(r.port)
        try:
            _hdr, data = probe.request(Cmd.READ_STATE, b"")
            assert struct.unpack_from("<IH", data) == (0, 5)
        finally:
            probe.close()
        assert r.server.counters["errors"] == 0  # no request hit an internal error
        assert r.server.counters["requests"] > 8_000  # fuzzed frames and probes answered
        print(f"fuzz over TCP: {sent} frames, {closed} connections closed by the server, "
              f"{stalled} frames left waiting for bytes that never came, "
              f"{r.server.counters['requests']} requests answered, "
              f"{r.server.counters['bad_frames']} bad frames")
