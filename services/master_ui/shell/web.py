"""The web application: pages, a JSON API for run control and validation, live frames.

The controller owns the test: `load` sends the editor's draft, only after it has passed
the UI server's validation (static model, rig band, predicted forces from the FRF the UI
holds; every problem at once, each naming its field; a refusal sends nothing); `identify`
and `start` act on the test loaded in the controller and take no spec. Commands come from
the station (tab) holding control (`station.py`). Blocking Zenoh queries run in worker
threads; frames go out through `Broadcaster` (drop-oldest per client).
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
from microvib.master_ui.shell.guard import RequestGuard, host_refusal
from microvib.master_ui.shell.hub import LabView
from microvib.master_ui.shell.plant import info_json
from microvib.master_ui.shell.settings import UiSettings
from microvib.master_ui.shell.station import (
    Control,
    Profiles,
    events_csv,
    note_sender,
    parse_upload,
    station_of,
)
from microvib.proto import messages as m
from microvib.proto.messages import to_builtins
from microvib.proto.sweepspec import load_any
from microvib.proto.testspec import SpecError, preset_names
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
        self.control = Control(note_sender(view))
        self.profiles = Profiles(Path(settings.profiles_path()))
        self.starlette = Starlette(routes=self._routes(), lifespan=self._lifespan)
        # Host, Origin and body size are checked before any route sees a request.
        self.app = RequestGuard(self.starlette, settings.allowed_hosts, settings.max_body_bytes)

    def _routes(self) -> list[Any]:
        return [
            Route("/", self.index),
            Route("/api/state", self.state),
            Route("/api/plant", self.plant),
            Route("/api/frf", self.frf),
            Route("/api/results", self.results),
            Route("/api/sweep", self.sweep),
            Route("/api/presets", self.presets),
            Route("/api/validate", self.validate, methods=["POST"]),
            Route("/api/cmd/{name}", self.cmd, methods=["POST"]),
            Route("/api/control", self.control_state),
            Route("/api/control/take", self.take_control, methods=["POST"]),
            Route("/api/events", self.events),
            Route("/api/events.csv", self.events_csv),
            Route("/api/profiles", self.profiles_list),
            Route("/api/profiles/save", self.profile_save, methods=["POST"]),
            Route("/api/profiles/toml", self.profile_toml, methods=["POST"]),
            Route("/api/profiles/upload", self.profile_upload, methods=["POST"]),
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
                    frame["control"] = self.control.state("")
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
        return _json({"status": status, "loaded_spec": self.view.loaded_spec_json,
                      "current_run": self.view.current_run,
                      "control": self.control.state(station_of(request.query_params, "station"))})

    async def plant(self, request: Request) -> Response:
        info = self.view.plant_info
        return _json(info_json(info) if info else None)

    async def frf(self, request: Request) -> Response:
        return _json(await asyncio.to_thread(frames.frf_json, self.view))

    async def results(self, request: Request) -> Response:
        return _json(frames.results_json(self.view))

    async def sweep(self, request: Request) -> Response:
        return _json(frames.sweep_json(self.view))

    async def presets(self, request: Request) -> Response:
        out = {}
        for name in preset_names():
            try:
                out[name] = [spec.model_dump(mode="json") for spec in load_any(name)]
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

    def _foreign(self, request: Request | WebSocket) -> str:
        """Why a request may not act on the lab ('' if it may): commands must come as JSON
        from this page's own origin, on one of the UI's own host names, so another web page
        in the operator's browser can neither post a command (a JSON POST from elsewhere
        needs a CORS preflight, which this app never grants) nor read the live stream, even
        through a name that rebinds to 127.0.0.1 (the guard checks this first; here again
        for a route called without it)."""
        why = host_refusal(dict(request.headers), self.settings.allowed_hosts)
        if why:
            return why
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
        station = station_of(request.headers)
        if name == "estop":  # an emergency stop is every station's, as a hardware button is
            if station:
                await asyncio.to_thread(self.control.note_estop, station)
        elif why := await asyncio.to_thread(self.control.why_not, station):
            return _json({"ok": False, "error": why, "field": "control", "sent": False}, 409)
        return await asyncio.to_thread(self._command, name, body)

    def _command(self, name: str, body: dict[str, Any]) -> Response:
        client = self.view.client
        steps: list[dict[str, Any]] = []
        if name == "load":
            if body.get("spec") is None:
                return _json({"ok": False, "error": "load: no spec in the request (the "
                              "editor's test as JSON)", "field": "spec", "sent": False}, 422)
            spec, verdict = self._check(body["spec"])
            if spec is None:
                return _json({**verdict, "sent": False}, 422)
            spec_json = spec.model_dump_json()
            reply = self._send(client.load_test, spec_json)
            steps.append({"cmd": "load_test", **reply})
            if not reply["ok"]:
                return _json({"ok": False, "steps": steps, **_refusal(reply)}, 409)
            self.view.loaded_spec_json = spec_json
            return _json({"ok": True, "steps": steps, "notes": verdict["notes"],
                          "frf_fill": reply.get("data", {}).get("frf_fill", [])})
        if name in ("identify", "start") and "spec" in body:
            return _json({"ok": False, "field": "spec", "sent": False, "error":
                          f"{name} acts on the test loaded in the controller, never on a "
                          "spec sent with it: load the draft first (Load)"}, 422)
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

    # --- control, events log, profiles -----------------------------------------------------

    async def control_state(self, request: Request) -> Response:
        return _json(self.control.state(station_of(request.query_params, "station")))

    async def take_control(self, request: Request) -> Response:
        if why := self._foreign(request):
            return _json({"ok": False, "error": why}, 403)
        station = station_of(request.headers)
        if not station:
            return _json({"ok": False, "error": "no station id (X-Microvib-Station)"}, 422)
        previous = await asyncio.to_thread(self.control.take, station)
        return _json({"ok": True, "previous": previous[:8], **self.control.state(station)})

    def _events_since(self, request: Request) -> list[dict[str, Any]]:
        try:
            since = int(request.query_params.get("since", "0"))
        except ValueError:
            since = 0
        with self.view.lock:
            return [e for e in self.view.events if e["id"] > since]

    async def events(self, request: Request) -> Response:
        return _json({"events": self._events_since(request)})

    async def events_csv(self, request: Request) -> Response:
        return Response(events_csv(self._events_since(request)), media_type="text/csv",
                        headers={"Content-Disposition": 'attachment; filename="events.csv"'})

    async def profiles_list(self, request: Request) -> Response:
        return _json(await asyncio.to_thread(self.profiles.listing))

    async def profile_save(self, request: Request) -> Response:
        if why := self._foreign(request):
            return _json({"ok": False, "error": why}, 403)
        body = await self._body(request)
        status, reply = await asyncio.to_thread(self.profiles.save, body.get("spec"))
        return _json(reply, status)

    async def profile_toml(self, request: Request) -> Response:
        """The editor's test as a TOML download (validated: every problem at once)."""
        if why := self._foreign(request):
            return _json({"ok": False, "error": why}, 403)
        text, issues = self.profiles.toml_of((await self._body(request)).get("spec"))
        if text is None:
            return _json({"ok": False, "issues": issues}, 422)
        return Response(text, media_type="application/toml")

    async def profile_upload(self, request: Request) -> Response:
        if why := self._foreign(request):
            return _json({"ok": False, "error": why}, 403)
        body = await self._body(request)
        status, reply = parse_upload(str(body.get("toml", "")))
        return _json(reply, status)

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
