"""The UI's request guard: an ASGI wrapper in front of every route.

- Host: only the UI's own names (`UiSettings.allowed_hosts`, loopback by default). A DNS
  rebinding page (evil.example resolving to 127.0.0.1) sends `Host: evil.example`; checking
  that Origin equals Host alone lets it through, because both name the attacker's domain.
- Origin, when sent, must be http(s) on an allowed name with the same port as Host.
- Request bodies are limited to `max_body_bytes` (a declared Content-Length over it is
  refused before reading; a chunked body is cut off when it passes the limit), so one POST
  cannot grow the process by its size.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Iterable, MutableMapping
from typing import Any

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
App = Callable[[Scope, Receive, Send], Awaitable[None]]

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")


def split_host(value: str) -> tuple[str, str]:
    """('name', 'port') of a Host header value ('[::1]:8080' -> ('::1', '8080'))."""
    value = value.strip().lower()
    if value.startswith("["):
        name, _, rest = value[1:].partition("]")
        return name, rest.removeprefix(":")
    name, _, port = value.partition(":")
    return name, port


def host_refusal(headers: dict[str, str], allowed: Iterable[str]) -> str:
    """Why a request's Host / Origin are not this UI's ('' when they are)."""
    names = {a.strip().lower().strip("[]") for a in allowed}
    host = headers.get("host", "")
    name, port = split_host(host)
    if name not in names:
        return f"host {host!r} is not this UI (allowed: {', '.join(sorted(names))})"
    origin = headers.get("origin")
    if origin is None:
        return ""
    scheme, sep, rest = origin.partition("://")
    o_name, o_port = split_host(rest)
    if not sep or scheme not in ("http", "https") or o_name not in names or o_port != port:
        return f"origin {origin} is not this UI"
    return ""


class RequestGuard:
    """Wraps an ASGI app: refuses foreign Host/Origin (HTTP 421 / WebSocket close 1008) and
    bodies over max_body_bytes (HTTP 413)."""

    def __init__(self, app: App, allowed_hosts: Iterable[str], max_body_bytes: int) -> None:
        self.app = app
        self.allowed = tuple(allowed_hosts)
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1")
                   for k, v in scope.get("headers", [])}
        why = host_refusal(headers, self.allowed)
        if why:
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 1008})
            else:
                await _plain(send, 421, why)
            return
        if scope["type"] == "http":
            declared = headers.get("content-length", "")
            if declared.isdigit() and int(declared) > self.max_body_bytes:
                await _plain(send, 413, f"request body over {self.max_body_bytes} bytes")
                return
            body = await self._read_body(receive)
            if body is None:
                await _plain(send, 413, f"request body over {self.max_body_bytes} bytes")
                return
            receive = _replay(body, receive)
        await self.app(scope, receive, send)

    async def _read_body(self, receive: Receive) -> bytes | None:
        """The whole body (a chunked one too), or None once it passes the limit: read here,
        bounded, so that no route ever holds more than max_body_bytes of it."""
        parts: list[bytes] = []
        seen = 0
        while True:
            msg = await receive()
            if msg["type"] != "http.request":
                return b"".join(parts)  # the client went away: the app sees an empty body
            parts.append(msg.get("body", b""))
            seen += len(parts[-1])
            if seen > self.max_body_bytes:
                return None
            if not msg.get("more_body", False):
                return b"".join(parts)


def _replay(body: bytes, receive: Receive) -> Receive:
    """A receive() that gives the buffered body once, then the connection's own messages."""
    done = False

    async def replay() -> Message:
        nonlocal done
        if not done:
            done = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()
    return replay


async def _plain(send: Send, status: int, text: str) -> None:
    body = text.encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"text/plain; charset=utf-8"),
                            (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})
