"""The web application: pages, a JSON API for run control and validation, live frames.

Commands reach the controller only through `/api/cmd/<name>`, and only after the editor's
spec has passed the UI server's validation (static model, rig band, predicted forces from
the FRF the UI holds); a refusal names the field and sends nothing. Blocking Zenoh queries
run in worker threads; frames go out through `Broadcaster` (drop-oldest per client).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import uvicorn
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket

from microvib.master_ui.core.validation import issues_json, validate
from microvib.master_ui.shell import frames, history
from microvib.master_ui.shell.broadcast import Broadcaster, dumps
from microvib.master_ui.shell.hub import LabView
from microvib.master_ui.shell.plant import info_json
from microvib.master_ui.shell.settings import UiSettings
from microvib.proto import messages as m
from microvib.proto.messages import to_builtins
from microvib.proto.testspec import SpecError, load_tests, preset_names
from microvib.proto.transport import Link

log = logging.getLogger("microvib.ui")
STATIC = Path(__file__).resolve().parent.parent / "static"
SIMPLE = {"stop": m.Stop, "estop": m.EStop, "reset": m.Reset}


def _json(data: Any, status: int = 200) -> Response:
    return Response(dumps(data), status_code=status, media_type="application/json")


class UiApp:
    """Routes and the frame loop around one LabView."""

    def __init__(self, view: LabView, settings: UiSettings) -> None:
        self.view = view
        self.settings = settings
        self.bus = Broadcaster(settings.queue_size)
        self.recordings = Path(settings.recordings_dir)
        self.app = Starlette(routes=self._routes(), lifespan=self._lifespan)

    def _routes(self) -> list[Any]:
        return [
            Route("/", self.index),
            Route("/api/state", self.state),
            Route("/api/plant", self.plant),
            Route("/api/frf", self.frf),
            Route("/api/results", self.results),
            Route("/api/presets", self.presets),
            Route("/api/validate", self.validate, methods=["POST"]),
            Route("/api/cmd/{name}", self.cmd, methods=["POST"]),
            Route("/api/history", self.history),
            Route("/api/recordings/{name}", self.recording),
            Route("/api/report/{run}", self.report),
            WebSocketRoute("/ws", self.ws),
            Mount("/static", StaticFiles(directory=STATIC), name="static"),
        ]

    @contextlib.asynccontextmanager
    async def _lifespan(self, app: Starlette) -> AsyncIterator[None]:
        task = asyncio.create_task(self._frames())
        try:
            yield
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    async def _frames(self) -> None:
        """Status frames at status_hz and live frames at live_hz, to every client."""
        s = self.settings
        period = 1.0 / max(s.status_hz, s.live_hz)
        last_status = last_live = 0.0
        since_event = 0
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(period)
            if not self.bus.clients:
                continue
            now = loop.time()
            try:
                if now - last_status >= 1.0 / s.status_hz - 1e-3:
                    frame = frames.status_frame(self.view, since_event, self.bus.counters())
                    if frame["events"]:
                        since_event = frame["events"][-1]["id"]
                    self.bus.offer_all(frame)
                    last_status = now
                if now - last_live >= 1.0 / s.live_hz - 1e-3:
                    self.bus.offer_by_view({
                        (w, hold): frames.live_frame(self.view, w, hold, s.max_points)
                        for w, hold in self.bus.views()})
                    last_live = now
            except Exception:  # a bad frame must not end the loop
                log.exception("frame loop")

    # --- pages and reads -----------------------------------------------------------------

    async def index(self, request: Request) -> Response:
        return FileResponse(STATIC / "index.html")

    async def state(self, request: Request) -> Response:
        status = frames.status_frame(self.view, 0, self.bus.counters())
        status["events"] = status["events"][-50:]
        return _json({"status": status, "loaded_spec": self.view.loaded_spec_json})

    async def plant(self, request: Request) -> Response:
        info = self.view.plant_info
        return _json(info_json(info) if info else None)

    async def frf(self, request: Request) -> Response:
        return _json(await asyncio.to_thread(frames.frf_json, self.view))

    async def results(self, request: Request) -> Response:
        return _json(frames.results_json(self.view))

    async def presets(self, request: Request) -> Response:
        out = {}
        for name in preset_names():
            try:
                out[name] = [spec.model_dump(mode="json") for spec in load_tests(name)]
            except SpecError as exc:
                log.warning("preset %s: %s", name, exc)
        return _json(out)

    # --- validation and commands ---------------------------------------------------------

    async def _body(self, request: Request) -> dict[str, Any]:
        try:
            body = await request.json()
        except ValueError:
            return {}
        return body if isinstance(body, dict) else {}

    @staticmethod
    def _foreign(request: Request | WebSocket) -> str:
        """Why a request may not act on the lab ('' if it may): commands must come as JSON
        from this page's own origin, so another web page in the operator's browser can
        neither post a command (a JSON POST from elsewhere needs a CORS preflight, which
        this app never grants) nor read the live stream."""
        origin = request.headers.get("origin")
        if origin is not None and origin.split("://", 1)[-1] != request.headers.get("host"):
            return f"origin {origin} is not this UI"
        if isinstance(request, Request) and request.method == "POST" and \
                request.headers.get("content-type", "").split(";")[0] != "application/json":
            return "commands are JSON (Content-Type: application/json)"
        return ""

    def _check(self, spec_data: Any) -> tuple[Any, dict[str, Any]]:
        spec, issues, notes = validate(spec_data, self.view.plant_info, self.view.frf)
        return spec, {"ok": spec is not None, "issues": issues_json(issues), "notes": notes}

    async def validate(self, request: Request) -> Response:
        if why := self._foreign(request):
            return _json({"ok": False, "error": why, "sent": False}, 403)
        body = await self._body(request)
        _, verdict = await asyncio.to_thread(self._check, body.get("spec"))
        return _json(verdict)

    async def cmd(self, request: Request) -> Response:
        name = request.path_params["name"]
        if why := self._foreign(request):
            return _json({"ok": False, "error": why, "sent": False}, 403)
        body = await self._body(request)
        if name not in ("load", "identify", "start", "abort", *SIMPLE):
            return _json({"ok": False, "error": f"unknown command {name!r}"}, 404)
        return await asyncio.to_thread(self._command, name, body)

    def _command(self, name: str, body: dict[str, Any]) -> Response:
        client = self.view.client
        steps: list[dict[str, Any]] = []
        if name in ("load", "identify", "start") and body.get("spec") is not None:
            spec, verdict = self._check(body["spec"])
            if spec is None:
                return _json({**verdict, "sent": False}, 422)
            spec_json = spec.model_dump_json()
            if name != "start" or spec_json != self.view.loaded_spec_json:
                reply = self._send(client.load_test, spec_json)
                steps.append({"cmd": "load_test", **reply})
                if not reply["ok"]:
                    return _json({"ok": False, "steps": steps, **_refusal(reply)}, 409)
                self.view.loaded_spec_json = spec_json
        if name == "load":
            return _json({"ok": True, "steps": steps})
        match name:
            case "identify":
                method = body.get("method") or "stepped"
                if method not in ("stepped", "multisine"):
                    return _json({"ok": False, "error": "method: stepped or multisine",
                                  "field": "method", "sent": bool(steps)}, 422)
                reply = self._send(client.identify, method)
            case "start":
                it = body.get("iterations")
                if it is not None and (not isinstance(it, int) or not 0 <= it <= 20):
                    return _json({"ok": False, "error": "iterations: 0 to 20",
                                  "field": "iterations", "sent": bool(steps)}, 422)
                reply = self._send(client.start, it)
            case "abort":
                reply = self._send(client.abort, str(body.get("reason") or "operator abort"))
            case _:
                reply = self._send(lambda: client.send(SIMPLE[name]()))
        steps.append({"cmd": name, **reply})
        status = 200 if reply["ok"] else 409
        return _json({"ok": reply["ok"], "steps": steps, **_refusal(reply)}, status)

    @staticmethod
    def _send(fn: Any, *args: Any) -> dict[str, Any]:
        try:
            reply = fn(*args)
        except TimeoutError as exc:
            return {"ok": False, "error": str(exc), "field": "", "state": ""}
        return to_builtins(reply)  # type: ignore[return-value]

    # --- history, downloads, websocket ---------------------------------------------------

    async def history(self, request: Request) -> Response:
        return _json(await asyncio.to_thread(history.history_json, self.view, self.recordings))

    async def recording(self, request: Request) -> Response:
        path = history.safe_recording(self.recordings, request.path_params["name"])
        if path is None:
            return _json({"error": "no such recording"}, 404)
        return FileResponse(path, filename=path.name)

    async def report(self, request: Request) -> Response:
        run = request.path_params["run"]
        try:
            html, name = await asyncio.to_thread(history.report_for, self.view,
                                                 self.recordings, run)
        except LookupError as exc:
            return _json({"error": str(exc)}, 404)
        return Response(html, media_type="text/html", headers={
            "Content-Disposition": f'attachment; filename="{name}"'})

    async def ws(self, websocket: WebSocket) -> None:
        if self._foreign(websocket):
            await websocket.close(code=1008)
            return
        hello = {"type": "hello", "rig": self.view.keys.rig,
                 "status_hz": self.settings.status_hz, "live_hz": self.settings.live_hz}
        await self.bus.serve(websocket, hello)


def _refusal(reply: dict[str, Any]) -> dict[str, Any]:
    if reply.get("ok"):
        return {}
    return {"error": reply.get("error", ""), "field": reply.get("field", ""), "sent": True}


def serve(settings: UiSettings, link: Link | None = None,
          sock: socket.socket | None = None) -> int:
    """Serve until signalled. The caller should bind `sock` and open the link (with the
    'ui' liveliness token) before the heavy imports, so the lab sees the UI early and a
    browser is never refused."""
    link = link or Link(settings.link, "ui")
    view = LabView(link, settings.recordings_dir)
    ui = UiApp(view, settings)
    server = uvicorn.Server(uvicorn.Config(ui.app, host=settings.host, port=settings.port,
                                           log_level="warning", lifespan="on"))
    port = sock.getsockname()[1] if sock is not None else settings.port
    log.info("ui up on http://%s:%d/ (rig %s)", settings.host, port, settings.link.rig)
    try:
        server.run(sockets=[sock] if sock is not None else None)
    finally:
        view.close()
        link.close()
    return 0
