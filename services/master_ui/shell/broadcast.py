"""Fan-out of frames to browsers: one bounded queue per client, drop-oldest, never block.

The producer (one asyncio task) builds each frame once and offers it to every client's
queue; a client whose queue is full loses its oldest frame (counted), so a slow or stalled
browser only ever costs itself frames, never the lab or the other browsers time.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
from typing import Any

from starlette.websockets import WebSocket, WebSocketDisconnect


def finite(obj: Any) -> Any:
    """obj with every NaN or infinite float replaced by None (JSON has neither)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    return obj


def dumps(obj: Any) -> str:
    """Compact JSON; a NaN anywhere (a sensor gone bad) becomes null instead of an error."""
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False)
    except ValueError:
        return json.dumps(finite(obj), separators=(",", ":"), allow_nan=False)


class ClientQueue:
    """Frames waiting for one browser. `window_s` is the client's chosen time window."""

    def __init__(self, maxsize: int = 4) -> None:
        self.queue: asyncio.Queue[str] = asyncio.Queue(maxsize=maxsize)
        self.window_s: float | None = None
        self.hold = "auto"
        self.dropped = 0
        self.sent = 0

    def offer(self, frame: str) -> None:
        if self.queue.full():
            with contextlib.suppress(asyncio.QueueEmpty):
                self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(frame)


class Broadcaster:
    """The set of connected clients."""

    def __init__(self, queue_size: int = 4) -> None:
        self.clients: set[ClientQueue] = set()
        self.queue_size = queue_size
        self.dropped_closed = 0

    def counters(self) -> dict[str, int]:
        return {"ws_clients": len(self.clients),
                "ws_dropped": self.dropped_closed + sum(c.dropped for c in self.clients),
                "ws_sent": sum(c.sent for c in self.clients)}

    def offer_all(self, frame: dict[str, Any]) -> None:
        text = dumps(frame)
        for c in list(self.clients):
            c.offer(text)

    def views(self) -> set[tuple[float | None, str]]:
        """The distinct (time window, hold) views the clients asked for."""
        return {(c.window_s, c.hold) for c in self.clients}

    def offer_by_view(self, frames: dict[tuple[float | None, str], dict[str, Any]]) -> None:
        """Each client gets the frame of its view (each frame serialised once)."""
        texts = {v: dumps(f) for v, f in frames.items()}
        for c in list(self.clients):
            text = texts.get((c.window_s, c.hold))
            if text is not None:
                c.offer(text)

    async def serve(self, ws: WebSocket, hello: dict[str, Any]) -> None:
        """Run one client until it disconnects: a sender and a receiver task."""
        await ws.accept()
        client = ClientQueue(self.queue_size)
        client.offer(dumps(hello))
        self.clients.add(client)
        sender = asyncio.create_task(self._send(ws, client))
        try:
            while True:
                msg = await ws.receive_json()
                if isinstance(msg, dict):
                    w = msg.get("window_s")
                    client.window_s = float(w) if isinstance(w, int | float) and \
                        0.005 <= w <= 10 else None
                    hold = msg.get("hold")
                    client.hold = hold if hold in ("auto", "live", "dwell") else "auto"
        except (WebSocketDisconnect, RuntimeError, ValueError):
            pass
        finally:
            self.clients.discard(client)
            self.dropped_closed += client.dropped
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await sender

    @staticmethod
    async def _send(ws: WebSocket, client: ClientQueue) -> None:
        with contextlib.suppress(WebSocketDisconnect, RuntimeError, OSError):
            while True:
                text = await client.queue.get()
                await ws.send_text(text)
                client.sent += 1
