"""The AMS/TCP server: asyncio, one task per connection plus its notification sender.

Requests of one connection are answered in order (a command edge waits for the controller
in a worker thread; the event loop keeps serving the others and the notifications).
Anything that is not AMS/TCP, a frame from an AMS Net ID outside the allow-list, or a peer
outside the allowed hosts closes that connection; nothing a client sends ends the server.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from typing import Any

from microvib.ads.core import ams
from microvib.ads.core.device import Device, Pending, Session
from microvib.ads.shell.settings import AccessPolicy
from microvib.proto import messages as m

log = logging.getLogger("microvib.ads")
Commander = Callable[[Any], m.CmdReply]  # sends one command; raises TimeoutError / OSError
_FILETIME_1970 = 116_444_736_000_000_000  # 100 ns ticks from 1601 to 1970


def filetime_now() -> int:
    return _FILETIME_1970 + time.time_ns() // 100


class AdsServer:
    """Serves `device` on host:port. Use start() / stop() inside a running event loop."""

    def __init__(self, device: Device, policy: AccessPolicy, commander: Commander,
                 notify_period_s: float = 0.01) -> None:
        self.device = device
        self.policy = policy
        self.commander = commander
        self.notify_period_s = notify_period_s
        self.counters = {"connections": 0, "refused_hosts": 0, "refused_net_ids": 0,
                         "bad_frames": 0, "requests": 0, "notifications": 0, "errors": 0}
        self._server: asyncio.Server | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._writers: set[asyncio.StreamWriter] = set()

    async def start(self, host: str, port: int) -> int:
        """Listen; returns the port (useful with port 0)."""
        self._server = await asyncio.start_server(self._serve, host, port)
        return int(self._server.sockets[0].getsockname()[1])

    async def stop(self) -> None:
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
        for writer in list(self._writers):
            writer.close()  # the connection's reader sees EOF and its task ends
        tasks = list(self._tasks)
        if tasks:
            await asyncio.wait(tasks, timeout=2.0)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = writer.get_extra_info("peername") or ("?", 0)
        if not self.policy.host_ok(str(peer[0])):
            self.counters["refused_hosts"] += 1
            log.warning("refused a connection from %s: not an allowed host", peer[0])
            writer.close()
            return
        self.counters["connections"] += 1
        session = Session(self.device)
        me = asyncio.current_task()
        notifier = asyncio.create_task(self._notify(session, writer))
        if me is not None:
            self._tasks.add(me)
        self._writers.add(writer)
        try:
            await self._requests(session, reader, writer, peer)
        except (ConnectionError, asyncio.IncompleteReadError):
            pass
        except Exception:  # a bug in one request ends its connection, not the server
            self.counters["errors"] += 1
            log.exception("connection from %s: internal error; closing it", peer[0])
        finally:
            notifier.cancel()
            self._tasks.discard(me)
            self._writers.discard(writer)
            writer.close()
            with contextlib.suppress(Exception):
                await writer.wait_closed()

    async def _requests(self, session: Session, reader: asyncio.StreamReader,
                        writer: asyncio.StreamWriter, peer: tuple) -> None:
        frames = ams.FrameReader()
        loop = asyncio.get_running_loop()
        while data := await reader.read(65536):
            try:
                packets = frames.feed(data)
                parsed = [ams.parse_header(p) for p in packets]
            except ams.FrameError as exc:
                self.counters["bad_frames"] += 1
                log.info("connection from %s: %s; closing it", peer[0], exc)
                return
            for hdr, payload in parsed:
                if not self.policy.net_id_ok(hdr.source_net_id):
                    self.counters["refused_net_ids"] += 1
                    log.warning("refused AMS Net ID %s from %s: not in the allow-list",
                                ams.net_id_text(hdr.source_net_id), peer[0])
                    return
                self.counters["requests"] += 1
                out = session.handle(hdr, payload, time.monotonic())
                if isinstance(out, Pending):
                    out = await loop.run_in_executor(None, self._send, session, out)
                if out is not None:
                    writer.write(out)
            await writer.drain()

    def _send(self, session: Session, p: Pending) -> bytes:
        """In a worker thread: the controller's verdict on a command edge."""
        try:
            reply = self.commander(p.command)
        except TimeoutError:
            reply = None
            error = ""
        except Exception as exc:  # no route to the controller
            reply, error = None, f"controller unreachable: {exc}"
        else:
            error = ""
        # the answer mutates the table: back on the event loop's thread
        fut = asyncio.run_coroutine_threadsafe(_call(session.complete, p, reply, error),
                                               self._loop)
        return fut.result()

    @property
    def _loop(self) -> asyncio.AbstractEventLoop:
        assert self._server is not None
        return self._server.get_loop()

    async def _notify(self, session: Session, writer: asyncio.StreamWriter) -> None:
        invoke = 0
        while not writer.is_closing():
            await asyncio.sleep(self.notify_period_s)
            if not session.notes:
                continue
            stamp = filetime_now()
            for (target, source), samples in session.due(time.monotonic()).items():
                invoke = (invoke + 1) % 2**32
                writer.write(ams.encode_packet(target, source, ams.Cmd.NOTIFICATION,
                                               ams.FLAG_REQUEST,
                                               ams.notification(stamp, samples), invoke))
                self.counters["notifications"] += len(samples)
            await writer.drain()


async def _call(fn: Callable[..., bytes], *args: Any) -> bytes:
    return fn(*args)
