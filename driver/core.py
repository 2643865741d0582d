"""The plant side's per-block logic as one pure object: a decoded drive block in, the sensor
blocks and events to publish out (no zenoh, no clock, no encoding).

`PlantCore` applies the rules of rules.py around a device's step: the pacing refusal of a
hardware plant, the tick accounting (`TickKeeper`: stale, resync, rewind, gap, jump), the
gap fill on the held command, force limiting, the watchdog and its ramp, the flag-change
events and the status. Every plant shell (the kit's `Driver`, and through it the simulated
plant) reads decode -> `PlantCore` -> encode; the wall clock stays in the shell, which
passes the idle time in (`wants_free_run`).

A device steps at the kit's tick labels: `step(force_n)`, or `step_at(k0, force_n)` when it
needs the label (a simulation keys its noise on the tick).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple, Protocol

import numpy as np

from microvib.driver.rules import EVENT_FIELDS, SafeLatch, TickKeeper, Watchdog, limit
from microvib.proto import messages as m

FS = m.TICK_RATE_HZ
Pacing = Literal["any", "realtime"]
Out = m.SensorBlock | m.Event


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
        """The plant's description (the kit fills in `rig`)."""
        ...

    def step(self, force_n: np.ndarray) -> np.ndarray | Step:
        """Apply force_n (n, 6) N, one row per tick (clamped, ramped by the kit), and return
        the n samples of every channel, (n, C) V, or a Step."""
        ...


@dataclass(frozen=True)
class DriverConfig:
    """The kit's timing and limits. hold (PlantInfo.watchdog_s) + ramp_s stay below 100 ms."""

    pacing: Pacing = "any"
    grace_s: float = 0.05          # wall time without drive before free-running
    free_block_ticks: int = 50     # block size while free-running (and of a gap's fill)
    ramp_s: float = 0.045          # watchdog ramp after the hold of PlantInfo.watchdog_s
    status_period_s: float = 0.2
    slip_s: float = 0.05           # realtime: behind the clock by more re-anchors it
    max_gap_ticks: int = 50_000    # a longer gap is jumped, not stepped
    max_block_ticks: int = 50_000  # a longer drive block is refused


class Served(NamedTuple):
    """What one drive block gave: `driven` (it counts as drive: the shell's idle clock
    restarts) and the messages to publish, in order."""

    driven: bool
    out: list[Out]


class PlantCore:
    """One plant's block logic (module docstring). Not thread-safe: the shell holds a lock."""

    def __init__(self, device: Device, info: m.PlantInfo, cfg: DriverConfig) -> None:
        self.device, self.info, self.cfg = device, info, cfg
        self._step = getattr(device, "step_at", None) or (lambda _k0, f: device.step(f))
        self.peak_n = info.limits.peak_force_n
        self.n_channels = len(info.channels)
        self.keeper = TickKeeper(cfg.max_gap_ticks)
        self.watchdog = Watchdog(round(info.watchdog_s * FS), round(cfg.ramp_s * FS))
        self.latch = SafeLatch()  # after a trip: zero force until a newer motion
        self.seq = self.blocks_in = 0
        self.drive_seen = self.last_realtime = self.free_running = False
        self.sat = self.endstop = 0
        self._tripped = False
        self._refused_epoch = -1
        self.session = ""  # this plant's session id (the shell's zenoh zid), in every block

    # --- drive blocks --------------------------------------------------------------------
    def on_drive(self, block: m.DriveBlock) -> Served:
        """One decoded drive block through the tick rules to the device."""
        out: list[Out] = []
        if self.cfg.pacing == "realtime" and not block.realtime:
            self.keeper.stale += 1
            if block.epoch != self._refused_epoch:  # once per controller session
                self._refused_epoch = block.epoch
                out.append(self.event(
                    "pacing_refused", "fast/step drive refused: this plant serves realtime "
                    "pacing only (run the controller with --pace realtime)", k0=block.k0,
                    pacing="fast"))
            return Served(False, out)
        self.drive_seen, self.last_realtime = True, block.realtime
        self.blocks_in += 1
        if block.n_ticks > self.cfg.max_block_ticks:
            out.append(self.event("refused", f"drive block of {block.n_ticks} ticks > "
                                  f"max_block_ticks {self.cfg.max_block_ticks}", k0=block.k0))
            return Served(True, out)
        d = self.keeper.on_drive(block.epoch, block.k0, tripped=self.watchdog.tripped,
                                 realtime=block.realtime, session=block.session)
        if d.action == "stale":
            s = self.keeper.stale
            if s <= 10 or s % 100 == 0:
                out.append(self.event(
                    "stale_dropped", f"stale drive block k0={block.k0} dropped (plant at "
                    f"{self.keeper.k_next}; {s} so far)", k0=block.k0, count=s))
            return Served(True, out)
        if d.action in ("resync", "rewind", "jump"):
            out.append(self.event(d.action, f"tick set to {block.k0} (epoch {block.epoch})",
                                  k0=block.k0, epoch=block.epoch))
        elif d.action == "gap":
            out.append(self.event("gap", f"{d.fill_ticks} ticks missing before "
                                  f"k0={block.k0}: stepped on the held command", k0=block.k0,
                                  ticks=d.fill_ticks))
            out += self.free_run(d.fill_ticks)
        self.free_running = False
        force = block.force_n_array()
        was = self.latch.latched
        if not self.latch.admit(block.session, block.motion):
            force = np.zeros_like(force)  # latched safe state: answered, never energised
        elif was:
            out.append(self.event("safe_released", f"new motion {block.motion}: legs driven "
                                  "again", k0=block.k0, session=block.session,
                                  motion=block.motion))
        out += self._stepped(force, fresh=True)
        return Served(True, out)

    def free_run(self, n_ticks: int) -> list[Out]:
        """n_ticks on the plant's own clock: the watchdog's held and ramped command, in
        blocks of at most free_block_ticks."""
        out: list[Out] = []
        while n_ticks > 0:
            n = min(n_ticks, self.cfg.free_block_ticks)
            out += self._stepped(self.watchdog.free(n), fresh=False)
            n_ticks -= n
        return out

    def _stepped(self, force_n: np.ndarray, fresh: bool) -> list[Out]:
        """Limit, step the device, one sensor block for ticks [k_next, +n) and its events."""
        k0, n = self.keeper.k_next, force_n.shape[0]
        cmd, sat = limit(force_n, self.peak_n)
        if fresh:
            self.watchdog.fresh(cmd)
        res = self._step(k0, cmd)
        res = res if isinstance(res, Step) else Step(np.asarray(res))
        self.keeper.advanced(n, fresh)
        block = m.SensorBlock.of(
            seq=self.seq, k0=k0, volts=np.asarray(res.volts, float).reshape(n, self.n_channels),
            force_applied_n=res.force_applied_n, accel6_true=res.accel6_true,
            saturated_legs=sat, endstop_legs=res.endstop_legs,
            watchdog_tripped=self.watchdog.tripped or self.latch.latched,
            free_running=not fresh, drive_epoch=self.keeper.epoch or 0,
            drive_session=self.keeper.session or 0, plant_session=self.session)
        self.seq += 1
        return [block, *self._flag_events(sat, res.endstop_legs, k0)]

    def _flag_events(self, sat: int, endstop: int, k0: int) -> list[Out]:
        """Events on changes of the watchdog, saturation and end-stop flags."""
        out: list[Out] = []
        tripped = self.watchdog.tripped
        if tripped != self._tripped:
            self._tripped = tripped
            out.append(self.event(
                "watchdog_tripped", "drive watchdog tripped: no fresh drive for "
                f"{1e3 * self.info.watchdog_s:.0f} ms, forces ramp to 0", k0=k0) if tripped
                else self.event("watchdog_cleared", "fresh drive again", k0=k0))
            if tripped and self.latch.trip():
                session, motion = self.latch.held
                out.append(self.event("safe_latched", "legs held at zero force until the "
                                      "controller is Reset and starts a new motion", k0=k0,
                                      session=session, motion=motion))
        if sat and sat != self.sat:
            out.append(self.event("saturation", f"force limited, legs mask {sat:#x}", k0=k0,
                                  legs=sat))
        if endstop and endstop != self.endstop:
            out.append(self.event("endstop", f"stroke end stop, legs mask {endstop:#x}",
                                  k0=k0, legs=endstop))
        self.sat, self.endstop = sat, endstop
        return out

    # --- events, free-running, status ----------------------------------------------------
    def event(self, kind: str, message: str, **data: object) -> m.Event:
        """A plant event; its severity is the kind's (rules.EVENT_FIELDS)."""
        return m.Event(k=self.keeper.k_next, source="plant", kind=kind,
                       message=message, severity=EVENT_FIELDS[kind][0],
                       data=data)

    def wants_free_run(self, idle_s: float, controller_alive: bool) -> bool:
        """After a first block, no drive for grace_s (idle_s, wall) and either realtime
        blocks stopped or the controller's token is gone (in fast/step pacing an idle
        controller holds emulated time)."""
        return self.drive_seen and idle_s > self.cfg.grace_s and (
            self.last_realtime or not controller_alive)

    def status(self, decode_errors: dict[str, int], session: str = "",
               loop: m.TaskInfo | None = None) -> m.PlantStatus:
        """The plant's status now; `session` is the shell's session id, `loop` its drive
        handler's statistics. A device with a `meters()` (dict of PlantStatus's leg_*
        fields) adds its drive meters."""
        meters = getattr(self.device, "meters", None)
        return m.PlantStatus(**(meters() if meters is not None else {}),
            k=self.keeper.k_next, free_running=self.free_running,
            watchdog_tripped=self.watchdog.tripped, blocks_in=self.blocks_in,
            stale_dropped=self.keeper.stale, decode_errors=decode_errors,
            saturated_legs=self.sat, endstop_legs=self.endstop, session=session, loop=loop)
