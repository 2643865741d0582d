"""A browser that stops reading costs only itself frames: over a real uvicorn server, a
stalled WebSocket client fills its socket, its queue drops, and a healthy client keeps
receiving every frame rate's worth of data."""

from __future__ import annotations

import asyncio
import base64
import contextlib
import os
import socket
import threading
import time

import pytest
import uvicorn
from starlette.applications import Starlette
from starlette.routing import WebSocketRoute

from microvib.master_ui.shell.broadcast import Broadcaster
from microvib.master_ui.shell.net import free_port

FRAME_BYTES = 200_000
PERIOD_S = 0.02


def _app(bus: Broadcaster, produced: list[int]) -> Starlette:
    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette):
        async def produce() -> None:
            payload = "x" * FRAME_BYTES
            while True:
                bus.offer_all({"type": "live", "n": produced[0], "data": payload})
                produced[0] += 1
                await asyncio.sleep(PERIOD_S)

        task = asyncio.create_task(produce())
        yield
        task.cancel()

    async def ws(websocket) -> None:
        await bus.serve(websocket, {"type": "hello"})

    return Starlette(routes=[WebSocketRoute("/ws", ws)], lifespan=lifespan)


def _stalled_client(port: int) -> socket.socket:
    """Open a WebSocket (raw handshake) and never read from it."""
    s = socket.create_connection(("127.0.0.1", port))
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
               f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
               "Sec-WebSocket-Version: 13\r\n\r\n").encode())
    return s


def test_stalled_browser_does_not_hold_up_the_others() -> None:
    ws_client = pytest.importorskip("websockets.sync.client")
    bus, produced, port = Broadcaster(queue_size=2), [0], free_port()
    server = uvicorn.Server(uvicorn.Config(_app(bus, produced), host="127.0.0.1", port=port,
                                           log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        deadline = time.monotonic() + 10
        while not server.started and time.monotonic() < deadline:
            time.sleep(0.02)
        stalled = _stalled_client(port)
        time.sleep(0.5)
        with ws_client.connect(f"ws://127.0.0.1:{port}/ws", max_size=None) as good:
            good.recv(timeout=5)  # hello
            t0, n0, received = time.monotonic(), produced[0], 0
            while time.monotonic() - t0 < 2.0:
                good.recv(timeout=5)
                received += 1
            made = produced[0] - n0
        stats = sorted((c.sent, c.dropped) for c in bus.clients)
        stalled.close()
    finally:
        server.should_exit = True
        thread.join(timeout=10)
    assert made >= 40  # the producer kept its rate (50 Hz nominal) for 2 s
    assert received >= 0.8 * made  # the healthy client got (nearly) every frame
    assert len(stats) == 1, stats  # the healthy client has left; the stalled one remains
    sent, dropped = stats[0]
    assert dropped > 20 and sent < made, stats  # it lost its own frames, nobody else's
