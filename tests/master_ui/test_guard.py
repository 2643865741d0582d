"""The UI's request guard (issue 14, findings 4 and 6): own Host names only, a matching
Origin, bounded request bodies, reports only from the recordings folder.

Driven as ASGI calls on the real UiApp (no server, no Zenoh): the stub view answers the
command routes."""

from __future__ import annotations

import asyncio
import json
import threading
from typing import Any

from microvib.master_ui.shell.guard import host_refusal
from microvib.master_ui.shell.settings import UiSettings
from microvib.master_ui.shell.web import UiApp
from tests.master_ui.test_web import StubClient, StubView


def _call(app: Any, method: str, path: str, headers: dict[str, str],
          chunks: list[bytes] | None = None) -> tuple[int, bytes]:
    """One HTTP request through the ASGI app: (status, body)."""
    chunks = list(chunks or [b""])
    sent: list[dict[str, Any]] = []

    async def receive() -> dict[str, Any]:
        body = chunks.pop(0) if chunks else b""
        return {"type": "http.request", "body": body, "more_body": bool(chunks)}

    async def send(msg: dict[str, Any]) -> None:
        sent.append(msg)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1",
             "method": method, "path": path, "raw_path": path.encode(), "query_string": b"",
             "root_path": "", "scheme": "http", "server": ("127.0.0.1", 8080),
             "client": ("127.0.0.1", 5000),
             "headers": [(k.lower().encode(), v.encode()) for k, v in headers.items()]}
    asyncio.run(app(scope, receive, send))
    start = next(msg for msg in sent if msg["type"] == "http.response.start")
    return start["status"], b"".join(msg.get("body", b"") for msg in sent
                                     if msg["type"] == "http.response.body")


def _app(tmp_path, **kw: Any) -> tuple[UiApp, StubClient]:
    client = StubClient()
    ui = UiApp(StubView(client), UiSettings(recordings_dir=str(tmp_path / "runs"), **kw))  # type: ignore[arg-type]
    return ui, client


# one page of this UI (a station holds control: tests/master_ui/test_station_browser.py)
JSON = {"content-type": "application/json", "x-microvib-station": "guard-test-page"}


def test_a_rebinding_host_is_refused_even_with_a_matching_origin(tmp_path):
    # Before the guard: HTTP 200 and the EStop sent (origin == host was all that was checked).
    ui, client = _app(tmp_path)
    evil = {"host": "evil.example:8080", "origin": "http://evil.example:8080", **JSON}
    status, body = _call(ui.app, "POST", "/api/cmd/estop", evil, [b"{}"])
    assert status == 421 and b"evil.example" in body
    status, _ = _call(ui.app, "GET", "/api/state", {"host": "evil.example:8080"})
    assert status == 421  # reading the lab's state from a rebound name is refused as well
    assert client.commands == []
    ok = {"host": "127.0.0.1:8080", "origin": "http://127.0.0.1:8080", **JSON}
    assert _call(ui.app, "POST", "/api/cmd/estop", ok, [b"{}"])[0] == 200
    assert _call(ui.app, "POST", "/api/cmd/stop", {"host": "localhost:8080", **JSON},
                 [b"{}"])[0] == 200  # no Origin: curl, scripts
    sent = [type(c).__name__ for c in client.commands if type(c).__name__ != "Note"]
    assert sent == ["EStop", "Stop"]  # (Notes: the station log's "took control")


def test_host_and_origin_rules():
    allowed = ["127.0.0.1", "localhost", "::1"]
    assert host_refusal({"host": "127.0.0.1:8080"}, allowed) == ""
    assert host_refusal({"host": "[::1]:8080", "origin": "http://[::1]:8080"}, allowed) == ""
    assert "origin" in host_refusal({"host": "127.0.0.1:8080",
                                     "origin": "http://127.0.0.1:9999"}, allowed)
    assert "origin" in host_refusal({"host": "127.0.0.1:8080",
                                     "origin": "http://evil.example:8080"}, allowed)
    assert "origin" in host_refusal({"host": "127.0.0.1:8080", "origin": "null"}, allowed)
    assert "host" in host_refusal({}, allowed)
    assert host_refusal({"host": "desk-pc.lab:8080"}, [*allowed, "desk-pc.lab"]) == ""


def test_a_configured_host_name_is_accepted(tmp_path):
    ui, client = _app(tmp_path, allowed_hosts=["rig-ui.lab"])
    headers = {"host": "rig-ui.lab:8080", "origin": "http://rig-ui.lab:8080", **JSON}
    assert _call(ui.app, "POST", "/api/cmd/reset", headers, [b"{}"])[0] == 200
    assert _call(ui.app, "POST", "/api/cmd/reset", {"host": "127.0.0.1:8080", **JSON},
                 [b"{}"])[0] == 421
    assert [type(c).__name__ for c in client.commands if type(c).__name__ != "Note"] == [
        "Reset"]


def test_request_bodies_are_limited(tmp_path):
    # Before: a 54 MB POST was read whole (the UI grew from 374 to 672 MB).
    ui, client = _app(tmp_path, max_body_bytes=4096)
    headers = {"host": "127.0.0.1:8080", **JSON}
    big = json.dumps({"reason": "x" * 10_000}).encode()
    status, _ = _call(ui.app, "POST", "/api/cmd/abort",
                      {**headers, "content-length": str(len(big))}, [big])
    assert status == 413
    # chunked (no Content-Length): cut off once it passes the limit
    status, _ = _call(ui.app, "POST", "/api/cmd/abort", headers,
                      [big[:3000], big[3000:6000], big[6000:]])
    assert status == 413
    assert client.commands == []
    small = b'{"reason": "operator"}'
    assert _call(ui.app, "POST", "/api/cmd/abort",
                 {**headers, "content-length": str(len(small))}, [small])[0] == 200


def test_reports_come_only_from_the_recordings_folder(tmp_path, monkeypatch):
    # Before: /api/report/<name> resolved <name> against the UI's working directory first.
    outside = tmp_path / "cwd"
    outside.mkdir()
    (outside / "secret.h5").write_bytes(b"not for the browser")
    monkeypatch.chdir(outside)
    ui, _ = _app(tmp_path)
    ui.view.lock = threading.Lock()  # what history.report_for takes from a LabView
    ui.view.runs, ui.view.frf_msg = {}, None
    (tmp_path / "runs").mkdir()
    host = {"host": "127.0.0.1:8080"}
    for ref in ("secret.h5", "..%2Fcwd%2Fsecret.h5", str(outside / "secret.h5")):
        status, body = _call(ui.app, "GET", f"/api/report/{ref}", host)
        assert status == 404, (ref, body)
        assert b"not for the browser" not in body


def test_any_station_may_emergency_stop_and_it_is_logged(tmp_path):
    """Control decides who may start or stop; an emergency stop is every station's (as a
    hardware button is), logged with the station that sent it."""
    ui, client = _app(tmp_path)
    a = {"host": "127.0.0.1:8080", "content-type": "application/json",
         "x-microvib-station": "page-a"}
    b = {**a, "x-microvib-station": "page-b"}
    assert _call(ui.app, "POST", "/api/cmd/reset", a, [b"{}"])[0] == 200  # a takes control
    assert _call(ui.app, "POST", "/api/cmd/stop", b, [b"{}"])[0] == 409
    assert _call(ui.app, "POST", "/api/cmd/estop", b, [b"{}"])[0] == 200
    names = [type(c).__name__ for c in client.commands]
    assert "EStop" in names and "Stop" not in names
    notes = [c.message for c in client.commands if type(c).__name__ == "Note"]
    assert any("emergency stop" in n and "holds control" in n for n in notes)
