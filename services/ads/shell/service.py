"""`microvib-ads` as a process: a Zenoh session (role `ads`) feeding the symbol table and
carrying command edges to controller/cmd, and the AMS/TCP server.

Zenoh delivers on its own threads; every message is handed to the event loop, so the
symbol table is touched by one thread only. The drive blocks (leg forces, up to 1000 per
second) are followed only once a client has used a GVL_Io symbol.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import time
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from microvib.ads.core import image
from microvib.ads.core.ams import net_id_bytes
from microvib.ads.core.device import Device, Identity
from microvib.ads.core.table import build_table
from microvib.ads.shell.server import AdsServer
from microvib.ads.shell.settings import AccessPolicy, AdsSettings
from microvib.proto import messages as m
from microvib.proto.codec import Codec
from microvib.proto.testspec import SpecError, load_tests, parse_spec
from microvib.proto.transport import Link, send_command

log = logging.getLogger("microvib.ads")


def software_version() -> tuple[int, int, int]:
    try:
        parts = [int(p) for p in version("microvib").split(".")[:3] if p.isdigit()]
    except PackageNotFoundError:
        parts = []
    parts += [0] * (3 - len(parts))
    return parts[0], parts[1], parts[2]


def make_device(settings: AdsSettings) -> Device:
    ident = Identity(net_id_bytes(settings.net_id), settings.ams_port,
                     version=software_version())
    return Device(ident, build_table(), load_tests)


class Bridge:
    """The Zenoh side: subscriptions into the device (on the loop), commands out."""

    def __init__(self, link: Link, device: Device, loop: asyncio.AbstractEventLoop,
                 timeout_s: float) -> None:
        self.link, self.device, self.loop, self.timeout_s = link, device, loop, timeout_s
        keys = link.keys
        self._subs = [
            link.subscribe(keys.controller_status, Codec(m.ControllerStatus), self._post),
            link.subscribe(keys.controller_events, Codec(m.Event), self._post),
            link.subscribe(keys.controller_run, Codec(m.RunDoc), self._post),
            link.subscribe(keys.controller_frf, Codec(m.FrfMsg), self._post),
            link.subscribe(keys.controller_results, Codec(m.ResultsMsg), self._post),
        ]
        self._drive: Any = None

    def _post(self, msg: Any) -> None:
        self.loop.call_soon_threadsafe(self.apply, msg)

    def apply(self, msg: Any) -> None:
        """On the loop: one message into the table."""
        table = self.device.table
        match msg:
            case m.ControllerStatus():
                image.apply_status(table, msg)
                self.device.status_at_s = time.monotonic()
            case m.Event():
                image.apply_event(table, msg)
            case m.RunDoc(kind="start", spec_json=text) if text:
                try:
                    spec = parse_spec(text)
                except SpecError:
                    return
                self.device.loaded = spec
                image.apply_test(table, spec)
            case m.FrfMsg():
                image.apply_frf(table, msg)
            case m.ResultsMsg():
                image.apply_results(table, msg)
            case m.DriveBlock():
                image.apply_drive(table, msg)

    def send(self, cmd: Any) -> m.CmdReply:
        """In a worker thread: one command through controller/cmd."""
        reply: m.CmdReply = send_command(self.link, cmd, self.timeout_s)
        return reply

    def tick(self) -> None:
        """On the loop, a few times a second: liveness and the lazy drive subscription."""
        if self.device.status_at_s is not None and not self.device.alive(time.monotonic()):
            image.controller_lost(self.device.table)
        if self.device.wants_drive and self._drive is None:
            self._drive = self.link.subscribe(self.link.keys.drive, Codec(m.DriveBlock),
                                              self._post)


async def run(settings: AdsSettings, stop: asyncio.Event,
              on_ready: Callable[[int], None] | None = None) -> None:
    loop = asyncio.get_running_loop()
    device = make_device(settings)
    link = await loop.run_in_executor(None, lambda: Link(settings.link, "ads", announce=False))
    try:
        bridge = Bridge(link, device, loop, settings.command_timeout_s)
        server = AdsServer(device, AccessPolicy(settings.allowed_net_ids,
                                                settings.allowed_hosts),
                           bridge.send, settings.notify_period_s)
        port = await server.start(settings.host, settings.port)
        link.announce()
        log.info("ADS server on %s:%d, AMS Net ID %s port %d", settings.host, port,
                 settings.net_id, settings.ams_port)
        if on_ready is not None:
            on_ready(port)
        while not stop.is_set():
            bridge.tick()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), 0.25)
        await server.stop()
    finally:
        link.close()


def serve(settings: AdsSettings) -> int:
    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await run(settings, stop)

    try:
        asyncio.run(main())
    except OSError as exc:
        log.error("cannot serve ADS on %s:%d: %s", settings.host, settings.port, exc)
        return 1
    return 0
