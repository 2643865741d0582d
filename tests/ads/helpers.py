"""An ADS server in a thread of the test process, fed by a fake controller (no Zenoh), and
raw AMS frames for talking to it."""

from __future__ import annotations

import asyncio
import socket
import struct
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from microvib.ads.core import ams
from microvib.ads.core.device import Device, Identity
from microvib.ads.core.table import build_table
from microvib.ads.shell.server import AdsServer
from microvib.ads.shell.settings import AccessPolicy
from microvib.proto import messages as m
from microvib.proto.testspec import load_tests

SERVER_NET_ID = "127.0.0.1.1.1"
CLIENT_NET_ID = "127.0.0.1.1.1"


def status(seq: str = "IDLE", k: int = 0, cycles: int = 0, runtime: str = "RUN"
           ) -> m.ControllerStatus:
    return m.ControllerStatus(k=k, pace="fast", block_ticks=250,
                              runtime_state=runtime, io_state="OP", sequencer_state=seq,
                              test_name="", phase="", progress=0.0,
                              task=m.TaskInfo(cycle_count=cycles, last_exec_us=1.0,
                                              max_exec_us=2.0, exceed_count=0))


@dataclass
class FakeController:
    """Answers commands like the PLC's sequencer would, in outline."""

    state: str = "IDLE"
    loaded: bool = False
    sent: list[Any] = field(default_factory=list)

    def __call__(self, cmd: Any) -> m.CmdReply:
        self.sent.append(cmd)
        ok = m.CmdReply(ok=True, state=self.state)
        match cmd:
            case m.LoadTest():
                if self.state not in ("IDLE", "READY", "DONE", "ABORTED"):
                    return self._no(f"sequencer {self.state}: cannot load a test now")
                self.loaded = True
                return ok
            case m.Identify() | m.Start():
                if not self.loaded:
                    return self._no("no test loaded", "spec")
                self.state = "IDENTIFYING" if isinstance(cmd, m.Identify) else "RUNNING"
                return m.CmdReply(ok=True, state=self.state, data={"run_uid": "u1"})
            case m.Stop() | m.Abort():
                if self.state not in ("IDENTIFYING", "RUNNING"):
                    return self._no(f"nothing to stop (sequencer {self.state})")
                self.state = "DONE"
                return ok
            case m.Reset():
                self.state = "IDLE"
                return ok
        return self._no("unexpected")

    def _no(self, why: str, fld: str = "") -> m.CmdReply:
        return m.CmdReply(ok=False, state=self.state, error=why, field=fld)


@dataclass
class Running:
    server: AdsServer
    device: Device
    port: int
    loop: asyncio.AbstractEventLoop
    controller: FakeController

    def post(self, fn: Any, *args: Any) -> None:
        """Run fn(*args) on the server's loop and wait for it."""
        done = threading.Event()

        def call() -> None:
            fn(*args)
            done.set()

        self.loop.call_soon_threadsafe(call)
        assert done.wait(5)

    def feed_status(self, st: m.ControllerStatus) -> None:
        from microvib.ads.core.image import apply_status

        def f() -> None:
            apply_status(self.device.table, st)
            self.device.status_at_s = time.monotonic()

        self.post(f)


@contextmanager
def running_server(port: int = 0, allowed: tuple[str, ...] = (CLIENT_NET_ID,),
                   alive: bool = True) -> Iterator[Running]:
    device = Device(Identity(ams.net_id_bytes(SERVER_NET_ID)), build_table(), load_tests)
    ctrl = FakeController()
    server = AdsServer(device, AccessPolicy(list(allowed), ["127.0.0.1/32"]), ctrl)
    loop = asyncio.new_event_loop()
    ready = threading.Event()
    box: dict[str, int] = {}

    def run() -> None:
        asyncio.set_event_loop(loop)
        box["port"] = loop.run_until_complete(server.start("127.0.0.1", port))
        ready.set()
        loop.run_forever()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    assert ready.wait(5)
    r = Running(server, device, box["port"], loop, ctrl)
    if alive:
        r.feed_status(status())
    try:
        yield r
    finally:
        asyncio.run_coroutine_threadsafe(server.stop(), loop).result(5)
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5)
        loop.close()


class RawClient:
    """AMS frames over one TCP connection; request() returns (ams header, data)."""

    def __init__(self, port: int, source: str = CLIENT_NET_ID, timeout_s: float = 3.0) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout_s)
        self.source = ams.net_id_bytes(source)
        self.target = ams.net_id_bytes(SERVER_NET_ID)
        self.invoke = 0
        self.reader = ams.FrameReader()
        self.pending: list[bytes] = []

    def send_raw(self, data: bytes) -> None:
        self.sock.sendall(data)

    def frame(self, cmd: int, data: bytes, port: int = ams.PLC_PORT,
              target: bytes | None = None) -> bytes:
        self.invoke += 1
        return ams.encode_packet((target or self.target, port), (self.source, 32905), cmd,
                                 ams.FLAG_REQUEST, data, self.invoke)

    def recv_packet(self) -> tuple[ams.AmsHeader, bytes]:
        """The next non-notification packet; ConnectionError when the server closed."""
        while True:
            while self.pending:
                hdr, data = ams.parse_header(self.pending.pop(0))
                if hdr.cmd != ams.Cmd.NOTIFICATION:
                    return hdr, data
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("closed by the server")
            self.pending += self.reader.feed(chunk)

    def request(self, cmd: int, data: bytes, **kw: Any) -> tuple[ams.AmsHeader, bytes]:
        self.send_raw(self.frame(cmd, data, **kw))
        return self.recv_packet()

    def closed(self, timeout_s: float = 2.0) -> bool:
        """True when the server closed the connection (within timeout_s)."""
        self.sock.settimeout(timeout_s)
        try:
            while True:
                chunk = self.sock.recv(65536)
                if not chunk:
                    return True
        except TimeoutError:
            return False
        except OSError:
            return True

    def close(self) -> None:
        self.sock.close()


def result_code(data: bytes) -> int:
    return int(struct.unpack_from("<I", data)[0]) if len(data) >= 4 else -1


def rw(group: int, offset: int, rlen: int, payload: bytes) -> bytes:
    return struct.pack("<IIII", group, offset, rlen, len(payload)) + payload


def rd(group: int, offset: int, length: int) -> bytes:
    return struct.pack("<III", group, offset, length)


def wr(group: int, offset: int, payload: bytes) -> bytes:
    return struct.pack("<III", group, offset, len(payload)) + payload
