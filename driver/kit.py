"""The driver kit: the contract's plumbing around a device that only describes itself and
steps (see DRIVER_GUIDE.md).

A device implements `Device`: `describe() -> PlantInfo` and `step(force_n) -> volts` (or a
`Step` with the applied force and end stops). `Driver` does the rest: the session with the
plant role's credentials, the `plant/info` queryable, the drive subscription with the
epoch/stale/gap rules (`rules.TickKeeper`), force limiting, the watchdog and its ramp,
free-running when the controller is gone (its liveliness token, watched with history) or
realtime blocks stop, sensor blocks, plant/status and plant/events, and the liveliness
token `alive/plant`, declared last.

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
from dataclasses import dataclass
from typing import Literal, Protocol

import msgspec
import numpy as np
import zenoh

from microvib.driver.rules import EVENT_FIELDS, TickKeeper, Watchdog, limit
from microvib.proto import messages as m
from microvib.proto.codec import Codec, ProtoError
from microvib.proto.transport import Link

log = logging.getLogger("microvib.driver")
S, FS = m.SCHEMA_VERSION, m.TICK_RATE_HZ
Pacing = Literal["any", "realtime"]


@dataclass
class Step:
    """What a device's step returns when it knows more than the voltages.

    volts: (n, C) V, sample t taken at the instant of tick k0 + t, before that tick's command
    acts. force_applied_n: (n, 6) N as measured (None: the rig cannot measure it).
    endstop_legs: legs at an end stop during these ticks (bit j = leg j + 1)."""

    volts: np.ndarray
    force_applied_n: np.ndarray | None = None
    endstop_legs: int = 0
    accel6_true: np.ndarray | None = None  # a simulation's true accel6 at O, (n, 6)


class Device(Protocol):
    """What a driver author writes."""

    def describe(self) -> m.PlantInfo:
        """The plant's description (the kit fills in `rig` and `schema`)."""
        ...

    def step(self, force_n: np.ndarray) -> np.ndarray | Step:
        """Apply force_n (n, 6) N, one row per tick (clamped, ramped by the kit), and return
        the n samples of every channel, (n, C) V, or a Step."""
        ...


@dataclass(frozen=True)
class DriverConfig:
    """The kit's timing. hold_s + ramp_s must stay below 100 ms (the contract)."""

    pacing: Pacing = "any"
    grace_s: float = 0.05          # wall time without drive before free-running
    free_block_ticks: int = 50     # block size while free-running
    ramp_s: float = 0.045          # watchdog ramp after the hold of PlantInfo.watchdog_s
    status_period_s: float = 0.2
    slip_s: float = 0.05           # realtime: behind the clock by more re-anchors it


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


class Driver:
    """Serves one Device on one Link (role plant, opened with announce=False)."""

    def __init__(self, device: Device, link: Link, cfg: DriverConfig | None = None) -> None:
        self.device, self.link, self.cfg = device, link, cfg or DriverConfig()
        info = device.describe()
        self.info = msgspec.structs.replace(info, rig=link.settings.rig)
        self.peak_n = self.info.limits.peak_force_n
        self.n_channels = len(self.info.channels)
        self.keeper = TickKeeper()
        self.watchdog = Watchdog(round(self.info.watchdog_s * FS), round(self.cfg.ramp_s * FS))
        self.pacer = _Pacer(self.cfg.slip_s)
        self.lock = threading.RLock()
        self.seq = self.blocks_in = 0
        self.controller_alive = False
        self.drive_seen = self.last_realtime = self.free_running = False
        self.last_drive = time.monotonic()
        self._edges = {"tripped": False, "sat": 0, "endstop": 0}
        self._refused_epoch = -1
        self._out, self._codec = Codec(object), Codec(m.DriveBlock)
        self._info_bytes = Codec(m.PlantInfo).encode(self.info)
        keys, s = link.keys, link.session
        self._pub = link.publisher(keys.sensors)
        self._pub_status = link.publisher(keys.plant_status)
        self._pub_events = link.publisher(keys.events("plant"))
        self._ents = [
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

    def _on_drive(self, sample: zenoh.Sample) -> None:
        key = self.link.keys.drive
        try:
            block = self._codec.decode(sample.payload.to_bytes())
        except ProtoError as exc:
            self.link.count_error(key, exc)
            n = self.link.decode_errors[key]
            if n == 1 or n % 1000 == 0:
                self.event("garbage", f"invalid payload on plant/drive ({n} so far): {exc}",
                           count=n)
            return
        try:
            with self.lock:
                self.apply(block)
        except Exception:  # a device bug must not kill zenoh's callback thread
            log.exception("driver: drive block k0=%d failed", block.k0)

    # --- the block path ------------------------------------------------------------------
    def apply(self, block: m.DriveBlock) -> None:
        """One drive block through the tick rules (rules.py) to the device."""
        if self.cfg.pacing == "realtime" and not block.realtime:
            self.keeper.stale += 1
            if block.epoch != self._refused_epoch:  # once per controller session
                self._refused_epoch = block.epoch
                self.event("pacing_refused", "fast/step drive refused: this plant serves "
                           "realtime pacing only (run the controller with --pace realtime)",
                           k0=block.k0, pacing="fast")
            return
        self.last_drive, self.drive_seen = time.monotonic(), True
        self.last_realtime = block.realtime
        self.blocks_in += 1
        d = self.keeper.on_drive(block.epoch, block.k0, tripped=self.watchdog.tripped,
                                 realtime=block.realtime)
        if d.action == "stale":
            s = self.keeper.stale
            if s <= 10 or s % 100 == 0:
                self.event("stale_dropped", f"stale drive block k0={block.k0} dropped (plant "
                           f"at {self.keeper.k_next}; {s} so far)", k0=block.k0, count=s)
            return
        if d.action in ("resync", "rewind", "jump"):
            self.event(d.action, f"tick set to {block.k0} (epoch {block.epoch})",
                       k0=block.k0, epoch=block.epoch)
        elif d.action == "gap":
            self.event("gap", f"{d.fill_ticks} ticks missing before k0={block.k0}: stepped "
                       "on the held command", k0=block.k0, ticks=d.fill_ticks)
            self.free_run(d.fill_ticks)
        self.free_running = False
        force = block.force_n_array()
        self.step(force, fresh=True)

    def free_run(self, n_ticks: int) -> None:
        """n_ticks on the plant's own clock: the watchdog's held and ramped command."""
        while n_ticks > 0:
            n = min(n_ticks, self.cfg.free_block_ticks)
            self.step(self.watchdog.free(n), fresh=False)
            n_ticks -= n

    def step(self, force_n: np.ndarray, fresh: bool) -> None:
        """Limit, step the device, publish one sensor block for ticks [k_next, +n)."""
        k0, n = self.keeper.k_next, force_n.shape[0]
        cmd, sat = limit(force_n, self.peak_n)
        if fresh:
            self.watchdog.fresh(cmd)
        out = self.device.step(cmd)
        res = out if isinstance(out, Step) else Step(np.asarray(out))
        self.keeper.advanced(n, fresh)
        fa = res.force_applied_n
        volts = np.asarray(res.volts, float).reshape(n, self.n_channels)
        self._pub.put(self._out.encode(m.SensorBlock.of(
            seq=self.seq, k0=k0, volts=volts, force_applied_n=fa,
            saturated_legs=sat, endstop_legs=res.endstop_legs,
            watchdog_tripped=self.watchdog.tripped, free_running=not fresh,
            drive_epoch=self.keeper.epoch or 0, accel6_true=res.accel6_true)))
        self.seq += 1
        self._flag_events(sat, res.endstop_legs, k0)

    def _flag_events(self, sat: int, endstop: int, k0: int) -> None:
        e, tripped = self._edges, self.watchdog.tripped
        if tripped != e["tripped"]:
            e["tripped"] = tripped
            if tripped:
                self.event("watchdog_tripped", f"drive watchdog tripped: no fresh drive for "
                           f"{1e3 * self.info.watchdog_s:.0f} ms, forces ramp to 0", k0=k0)
            else:
                self.event("watchdog_cleared", "fresh drive again", k0=k0)
        if sat and sat != e["sat"]:
            self.event("saturation", f"force limited, legs mask {sat:#x}", k0=k0, legs=sat)
        if endstop and endstop != e["endstop"]:
            self.event("endstop", f"stroke end stop, legs mask {endstop:#x}", k0=k0,
                       legs=endstop)
        e["sat"], e["endstop"] = sat, endstop

    def event(self, kind: str, message: str, **data: object) -> None:
        """Publish a plant event; its severity is the kind's (rules.EVENT_FIELDS)."""
        severity = EVENT_FIELDS[kind][0]
        self._pub_events.put(self._out.encode(m.Event(
            k=self.keeper.k_next, source="plant", kind=kind, message=message,
            severity=severity, data=data)))  # type: ignore[arg-type]
        if severity != "info":
            log.warning("%s: %s", kind, message)

    # --- free-running and status ---------------------------------------------------------
    def should_free_run(self, now: float) -> bool:
        """After a first block, no drive for grace_s and either realtime blocks stopped or
        the controller's token is gone (in fast/step pacing an idle controller holds time)."""
        return self.drive_seen and now - self.last_drive > self.cfg.grace_s and (
            self.last_realtime or not self.controller_alive)

    def run(self, stop: threading.Event) -> None:
        """Free-run on the device clock and publish status until `stop` is set."""
        b = self.cfg.free_block_ticks
        paced = getattr(self.device, "paced", False)
        next_status = 0.0
        while not stop.is_set():
            now = time.monotonic()
            with self.lock:
                free = self.should_free_run(now)
                if free and not self.free_running:
                    self.free_running = True
                    self.pacer.anchor(self.keeper.k_next)
                k_end = self.keeper.k_next + b
            if not free:
                stop.wait(b / FS)
            else:
                if not paced:  # the wall clock stands in for the device's (outside the lock)
                    self.pacer.wait(k_end)
                with self.lock:
                    if self.should_free_run(time.monotonic()):
                        self.free_run(b)
            if now >= next_status:
                next_status = now + self.cfg.status_period_s
                self._status()

    def _status(self) -> None:
        self._pub_status.put(self._out.encode(m.PlantStatus(
            k=self.keeper.k_next, free_running=self.free_running,
            watchdog_tripped=self.watchdog.tripped, blocks_in=self.blocks_in,
            stale_dropped=self.keeper.stale, decode_errors=dict(self.link.decode_errors))))

    def close(self) -> None:
        for ent in self._ents:
            ent.undeclare()
