"""The driver kit: the contract's plumbing around a device that only describes itself and
steps (see DRIVER_GUIDE.md).

A device implements `Device`: `describe() -> PlantInfo` and `step(force_n) -> volts` (or a
`Step` with the applied force and end stops). `Driver` is the shell around the pure
`core.PlantCore` (decode -> core -> encode): the session with the plant role's credentials,
the `plant/info` queryable, the drive subscription (the core applies the epoch/stale/gap
rules, limiting, the watchdog and its ramp), free-running when the controller is gone (its
liveliness token, watched with history) or realtime blocks stop, sensor blocks,
plant/status (with the session id) and plant/events, and the liveliness token
`alive/plant`, declared last.

Pacing: `pacing="any"` (a simulator) answers every block as soon as it is stepped.
`pacing="realtime"` (hardware) serves realtime drive blocks only: a fast or step block is
refused with a `pacing_refused` event (a streaming ADC cannot hold its clock while the
controller idles). Driven blocks are stepped as they come (the controller's realtime
deadlines pace them); free-running is paced by the device's clock: a device whose `step()`
blocks until its ADC delivered the ticks sets `paced = True`, for any other the kit stands
in with the wall clock.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterable
from typing import Protocol

import msgspec
import zenoh

from microvib.driver.core import Device, DriverConfig, Out, Pacing, PlantCore, Step
from microvib.proto import messages as m
from microvib.proto.codec import Codec, ProtoError
from microvib.proto.loopstats import BlockLoopStats
from microvib.proto.transport import Link

__all__ = ["Device", "Driver", "DriverConfig", "Pacing", "Step"]
log = logging.getLogger("microvib.driver")
FS = m.TICK_RATE_HZ


class _Pacer:
    """Realtime pacing on the wall clock for a device without a clock of its own."""

    def __init__(self, slip_s: float) -> None:
        self.slip_s, self.origin, self.k_origin = slip_s, 0.0, 0

    def anchor(self, k: int) -> None:
        self.origin, self.k_origin = time.monotonic(), k

    def wait(self, k_end: int) -> None:
        due = self.origin + (k_end - self.k_origin) / FS
        late = time.monotonic() - due
        if late > self.slip_s:  # a stall: move on, no burst to catch up
            self.anchor(k_end)
        elif late < 0:
            time.sleep(-late)


class _Declared(Protocol):
    """A zenoh declaration (queryable, subscriber) to undeclare at close."""

    def undeclare(self) -> object: ...


class Driver:
    """Serves one Device on one Link (role plant, opened with announce=False)."""

    def __init__(self, device: Device, link: Link, cfg: DriverConfig | None = None) -> None:
        self.device, self.link, self.cfg = device, link, cfg or DriverConfig()
        info = msgspec.structs.replace(device.describe(), rig=link.settings.rig)
        self.core = PlantCore(device, info, self.cfg)
        self.info = info
        self.pacer = _Pacer(self.cfg.slip_s)
        self.lock = threading.RLock()
        self.controller_alive = False
        self.last_drive = time.monotonic()
        self.busy_s = 0.0  # wall time spent in the core on drive blocks (decode excluded)
        self.loop = BlockLoopStats()  # the drive handler's statistics, in plant/status
        self._motion = -1
        self._codec, self._out = Codec(m.DriveBlock), Codec(object)
        self._info_bytes = Codec(m.PlantInfo).encode(info)
        self._session = str(link.session.zid())
        self.core.session = self._session
        keys, s = link.keys, link.session
        self._pub = link.publisher(keys.sensors)
        self._pub_status = link.publisher(keys.plant_status)
        self._pub_events = link.publisher(keys.events("plant"))
        self._ents: list[_Declared] = [
            s.declare_queryable(keys.plant_info, self._on_info),
            s.liveliness().declare_subscriber(keys.alive("controller"), self._on_presence,
                                              history=True),
            s.declare_subscriber(keys.drive, self._on_drive),
        ]
        link.announce()  # last: present means answering plant/info and taking drive

    # --- zenoh callbacks -----------------------------------------------------------------
    def _on_info(self, query: zenoh.Query) -> None:
        try:
            query.reply(self.link.keys.plant_info, self._info_bytes)
        finally:
            query.drop()

    def _on_presence(self, sample: zenoh.Sample) -> None:
        self.controller_alive = sample.kind == zenoh.SampleKind.PUT
        if not self.controller_alive:
            with self.lock:
                self.core.keeper.master_gone()  # a restarted controller's session may come

    def _on_drive(self, sample: zenoh.Sample) -> None:
        key = self.link.keys.drive
        try:
            block = self._codec.decode(sample.payload.to_bytes())
        except ProtoError as exc:
            self.link.count_error(key, exc)
            n = self.link.decode_errors[key]
            if n == 1 or n % 1000 == 0:
                self.publish([self.core.event(
                    "garbage", f"invalid payload on plant/drive ({n} so far): {exc}",
                    count=n)])
            return
        try:
            self.apply(block)
        except Exception:  # a device bug must not kill zenoh's callback thread
            log.exception("driver: drive block k0=%d failed", block.k0)

    # --- decode -> core -> encode --------------------------------------------------------
    def apply(self, block: m.DriveBlock) -> None:
        """One decoded drive block through the core; its output published."""
        arrival = time.perf_counter()
        with self.lock:
            if block.motion != self._motion:  # a new motion: its own max execution time
                self._motion = block.motion
                self.loop.run_started()
            t0 = time.perf_counter()
            served = self.core.on_drive(block)
            exec_s = time.perf_counter() - t0
            self.busy_s += exec_s
            self.loop.record(block.k0, block.n_ticks, arrival, exec_s, block.realtime,
                             block.session)
            if served.driven:
                self.last_drive = time.monotonic()
            self.publish(served.out)

    def publish(self, out: Iterable[Out]) -> None:
        """Sensor blocks on plant/sensors, events on plant/events (warnings logged)."""
        for msg in out:
            if isinstance(msg, m.SensorBlock):
                self._pub.put(self._out.encode(msg))
                continue
            self._pub_events.put(self._out.encode(msg))
            if msg.severity != "info":
                log.warning("%s: %s", msg.kind, msg.message)

    # --- free-running and status ---------------------------------------------------------
    def _wants_free_run(self) -> bool:
        return self.core.wants_free_run(time.monotonic() - self.last_drive,
                                        self.controller_alive)

    def run(self, stop: threading.Event) -> None:
        """Free-run on the device clock and publish status until `stop` is set."""
        b = self.cfg.free_block_ticks
        paced = getattr(self.device, "paced", False)
        next_status = 0.0
        while not stop.is_set():
            now = time.monotonic()
            with self.lock:
                free = self._wants_free_run()
                if free and not self.core.free_running:
                    self.core.free_running = True
                    self.pacer.anchor(self.core.keeper.k_next)
                k_end = self.core.keeper.k_next + b
            if not free:
                stop.wait(b / FS)
            else:
                if not paced:  # the wall clock stands in for the device's (outside the lock)
                    self.pacer.wait(k_end)
                with self.lock:
                    if self._wants_free_run():
                        self.publish(self.core.free_run(b))
            if now >= next_status:
                next_status = now + self.cfg.status_period_s
                with self.lock:
                    st = self.core.status(dict(self.link.decode_errors), self._session,
                                          self.loop.info())
                self._pub_status.put(self._out.encode(st))

    def close(self) -> None:
        for ent in self._ents:
            try:
                ent.undeclare()
            except Exception:  # closing anyway
                log.debug("undeclare failed", exc_info=True)
