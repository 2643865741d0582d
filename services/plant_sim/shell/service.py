"""The plant service: drive blocks in, sensor blocks out, over Zenoh.

- Subscribes `plant/drive` (DriveBlock); each accepted block is integrated by the core
  `Plant` and answered by one SensorBlock on `plant/sensors` with the same k0 and n_ticks
  (its own `seq`, the flags, `drive_epoch`, and the true noise-free accel6 at O in
  `accel6_true`: a verification dataset for recordings). Tick accounting: core/ticks.py
  (stale blocks dropped and counted, a new epoch resynchronises, short gaps are free-run).
- Free-running: a real rig does not stop. When the drive stops (after `grace_s` of wall
  clock) and the master is gone (its liveliness token is absent, or the last drive block was
  paced in real time, where a pause means a lost master), the plant integrates on its own at
  real-time rate in blocks of `free_run_block_ticks`, not fresh, so its drive watchdog trips
  after the rig's watchdog_s and ramps the forces down; those blocks carry
  free_running=True. In fast/step pacing an idle controller holds emulated time, so the
  plant waits instead.
- `plant/info` queryable: the encoded PlantInfo (core/info.py). `plant/status` (~5 Hz) and
  `plant/events` (watchdog trip/clear, end stop, saturation, stale blocks, resync, gaps,
  garbage). Liveliness token `alive/plant`.
Physics runs under one lock, in the subscriber's callback or in the free-run thread.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Annotated, Any, Literal

import numpy as np
import zenoh
from pydantic import Field

from microvib.plant_sim.core.info import plant_info
from microvib.plant_sim.core.plant import Plant
from microvib.plant_sim.core.rig import Rig
from microvib.plant_sim.core.ticks import SafeLatch, TickKeeper
from microvib.proto import messages as m
from microvib.proto import realtime as rt
from microvib.proto.codec import Codec, ProtoError
from microvib.proto.settings import Frozen, LinkSettings
from microvib.proto.transport import Link

log = logging.getLogger("microvib.plant")


class PlantSettings(Frozen):
    """Settings of the plant process (TOML + MICROVIB_PLANT_<FIELD> environment)."""

    link: LinkSettings = Field(default_factory=LinkSettings)
    rig_file: str = ""  # "" -> the bundled paper rig
    model: Literal["nonlinear", "linear", "passthrough"] = "nonlinear"
    grace_s: Annotated[float, Field(gt=0, le=10)] = 0.05
    free_run_block_ticks: Annotated[int, Field(ge=1, le=5000)] = 50
    status_period_s: Annotated[float, Field(gt=0, le=60)] = 0.2
    # SCHED_FIFO, locked memory, 1 ns timer slack in realtime runs (proto/realtime.py)
    realtime: rt.RealtimeSettings = rt.RealtimeSettings()
    max_gap_ticks: Annotated[int, Field(ge=0, le=10_000_000)] = 50_000
    max_block_ticks: Annotated[int, Field(ge=1, le=50_000)] = 50_000


class _Edges:
    """Previous flags, so that events fire on changes only."""

    def __init__(self) -> None:
        self.sat = 0
        self.endstop = 0
        self.tripped = False


class PlantService:
    """One running plant (see the module docstring). `run()` blocks until `stop()`."""

    def __init__(self, settings: PlantSettings, rig: Rig) -> None:
        self.settings = settings
        self.rig = rig
        self.plant = Plant(rig, settings.model, max_block=settings.max_block_ticks)
        self.keeper = TickKeeper(settings.max_gap_ticks)
        self.latch = SafeLatch()
        n, c = settings.max_block_ticks, self.plant.n_channels
        self._cmd = np.zeros((n, 6))
        self._volts = np.zeros((n, c))
        self._fapp = np.zeros((n, 6))
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._edges = _Edges()
        self.seq = 0
        self.blocks_in = 0
        # drive meters for plant/status: peaks since the last status (under self._lock)
        self._meter_force = np.zeros(6)
        self._meter_current = np.zeros(6)
        self._meter_stroke = np.zeros(6)
        self.busy_s = 0.0  # wall time spent on drive blocks (decode excluded)
        self.free_running = False
        self._last_drive = time.monotonic()
        self._drive_seen = False
        self._last_realtime = False
        self._controller_alive = False
        self._drive_codec: Codec[m.DriveBlock] = Codec(m.DriveBlock)
        self._out = Codec(object)
        self._info = self._out.encode(plant_info(rig, settings.model, settings.link.rig))
        self.link = Link(settings.link, "plant", announce=False)
        self._declare()
        self.link.announce()  # last: whoever sees the token finds our queryable and subscriber

    # --- set-up ---------------------------------------------------------------------------

    def _declare(self) -> None:
        keys, session = self.link.keys, self.link.session
        self._pub_sensors = self.link.publisher(keys.sensors)
        self._pub_events = self.link.publisher(keys.events("plant"))
        self._pub_status = self.link.publisher(keys.plant_status)
        self._queryable = session.declare_queryable(keys.plant_info, self._on_query)
        self._live = session.liveliness().declare_subscriber(
            keys.alive("controller"), self._on_presence, history=True)
        self._sub = session.declare_subscriber(keys.drive, self._on_drive_sample)

    def warm_up(self) -> None:
        """Compile the kernels (numba) on a throwaway plant, so the first block is fast."""
        scratch = Plant(self.rig, self.settings.model, max_block=2)
        scratch.step_block(0, np.zeros((2, 6)), np.zeros((2, self.plant.n_channels)),
                           np.zeros((2, 6)))

    # --- callbacks (zenoh threads) --------------------------------------------------------

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            query.reply(self.link.keys.plant_info, self._info)
        finally:
            query.drop()

    def _on_presence(self, sample: zenoh.Sample) -> None:
        self._controller_alive = sample.kind == zenoh.SampleKind.PUT
        if not self._controller_alive:
            with self._lock:
                self.keeper.master_gone()  # a restarted controller's session may come

    def _on_drive_sample(self, sample: zenoh.Sample) -> None:
        key = self.link.keys.drive
        try:
            block = self._drive_codec.decode(sample.payload.to_bytes())
        except ProtoError as exc:
            self.link.count_error(key, exc)
            n = self.link.decode_errors[key]
            if n == 1 or n % 1000 == 0:
                self._event("garbage", f"invalid payload on plant/drive ({n} so far): {exc}",
                            "warning", {"count": n})
            return
        try:
            with self._lock:
                t0 = time.perf_counter()
                self._apply(block)
                self.busy_s += time.perf_counter() - t0
        except Exception:  # a bug must not kill zenoh's callback thread
            log.exception("plant: drive block k0=%d failed", block.k0)

    # --- the block path -------------------------------------------------------------------

    def _apply(self, block: m.DriveBlock) -> None:
        self._last_drive = time.monotonic()
        self._drive_seen = True
        self._last_realtime = block.realtime
        self.blocks_in += 1
        n = block.n_ticks
        if n > self._cmd.shape[0]:
            self._event("refused", f"drive block of {n} ticks > max_block_ticks "
                        f"{self._cmd.shape[0]}", "error", {"k0": block.k0})
            return
        d = self.keeper.on_drive(block.epoch, block.k0, tripped=self._edges.tripped,
                                 realtime=block.realtime, session=block.session)
        if d.action == "stale":
            s = self.keeper.stale
            if s <= 10 or s % 100 == 0:
                self._event("stale_dropped", f"stale drive block k0={block.k0} dropped "
                            f"(plant at {self.keeper.k_next}; {s} so far)", "warning",
                            {"k0": block.k0, "count": s})
            return
        if d.action in ("resync", "rewind", "jump"):
            self._event(d.action, f"tick set to {block.k0} (epoch {block.epoch})", "info",
                        {"k0": block.k0, "epoch": block.epoch})
        elif d.action == "gap":
            self._event("gap", f"{d.fill_ticks} ticks missing before k0={block.k0}: "
                        "free-run on the held command", "warning",
                        {"k0": block.k0, "ticks": d.fill_ticks})
            self._free_run(d.fill_ticks)
        self.free_running = False
        if self._admit(block):
            self._cmd[:n] = block.force_n_array()
        else:
            self._cmd[:n] = 0.0  # latched safe state: answered, never energised
        self._step(n, fresh=True)

    def _admit(self, block: m.DriveBlock) -> bool:
        """The latch's verdict on an accepted block (rules.SafeLatch), with its events."""
        was = self.latch.latched
        ok = self.latch.admit(block.session, block.motion)
        if was and ok:
            self._event("safe_released", f"new motion {block.motion}: legs driven again",
                        "info", {"k0": block.k0, "session": block.session,
                                 "motion": block.motion})
        return ok

    def _free_run(self, n_ticks: int) -> None:
        """Integrate n_ticks on the plant's own clock (not fresh), in free-run blocks."""
        b = self.settings.free_run_block_ticks
        while n_ticks > 0:
            k = min(b, n_ticks, self._cmd.shape[0])
            self._step(k, fresh=False)
            n_ticks -= k

    def _step(self, n: int, fresh: bool) -> None:
        k0 = self.keeper.k_next
        flags = self.plant.step_block(k0, self._cmd[:n], self._volts[:n], self._fapp[:n],
                                      fresh)
        self.keeper.advanced(n, fresh)
        self._meter(n)
        msg = m.SensorBlock.of(
            seq=self.seq, k0=k0, volts=self._volts[:n], force_applied_n=self._fapp[:n],
            saturated_legs=flags.saturated_legs, endstop_legs=flags.endstop_legs,
            watchdog_tripped=flags.watchdog_tripped or self.latch.latched,
            free_running=not fresh, drive_epoch=self.keeper.epoch or 0,
            accel6_true=self.plant.accel_platform[:n],
            drive_session=self.keeper.session or 0)
        self._pub_sensors.put(self._out.encode(msg))
        self.seq += 1
        self._flag_events(flags, k0)

    def _meter(self, n: int) -> None:
        """Fold the block into the drive meters (a few 6-vectors: no allocation worth
        counting). Stroke from the linearised kinematics, leg extension = J pose."""
        np.maximum(self._meter_force, np.abs(self._fapp[:n]).max(axis=0), out=self._meter_force)
        np.maximum(self._meter_current, np.abs(self.plant.currents_a),
                   out=self._meter_current)
        self._meter_stroke[:] = np.abs(self.plant.model.jac @ self.plant.state[:6])

    def _flag_events(self, flags: Any, k0: int) -> None:
        e = self._edges
        if flags.watchdog_tripped != e.tripped:
            e.tripped = flags.watchdog_tripped
            if e.tripped:
                self._event("watchdog_tripped", "drive watchdog tripped: no fresh drive for "
                            f"{self.rig.actuator.watchdog_s * 1000:.0f} ms, forces ramp to 0",
                            "error", {"k0": k0})
                if self.latch.trip():
                    session, motion = self.latch.held
                    self._event("safe_latched", "legs held at zero force until the "
                                "controller is Reset and starts a new motion", "error",
                                {"k0": k0, "session": session, "motion": motion})
            else:
                self._event("watchdog_cleared", "fresh drive again", "info", {"k0": k0})
        if flags.saturated_legs and flags.saturated_legs != e.sat:
            self._event("saturation", f"force saturated, legs mask {flags.saturated_legs:#x}",
                        "warning", {"k0": k0, "legs": flags.saturated_legs})
        if flags.endstop_legs and flags.endstop_legs != e.endstop:
            self._event("endstop", f"stroke end stop, legs mask {flags.endstop_legs:#x}",
                        "error", {"k0": k0, "legs": flags.endstop_legs})
        e.sat, e.endstop = flags.saturated_legs, flags.endstop_legs

    def _event(self, kind: str, message: str, severity: m.Severity, data: dict[str, object]
               ) -> None:
        ev = m.Event(k=self.keeper.k_next, source="plant", kind=kind,
                     message=message, severity=severity, data=data)
        self._pub_events.put(self._out.encode(ev))
        if severity != "info":
            log.warning("%s: %s", kind, message)

    # --- the free-run / status thread -----------------------------------------------------

    def _should_free_run(self, now: float) -> bool:
        if not self._drive_seen or now - self._last_drive < self.settings.grace_s:
            return False  # (before a first drive block there is no clock to carry on)
        if self._drive_seen and self._last_realtime:
            return True
        return not self._controller_alive

    def run(self) -> None:
        """Free-run and status loop; returns after stop()."""
        block_s = self.settings.free_run_block_ticks / m.TICK_RATE_HZ
        next_status = deadline = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if self._should_free_run(now):
                if not self.free_running:
                    deadline = now
                while deadline <= now and not self._stop.is_set():
                    with self._lock:
                        if self._should_free_run(time.monotonic()):
                            self.free_running = True
                            self._free_run(self.settings.free_run_block_ticks)
                    deadline += block_s
                    if now - deadline > 0.5:  # far behind (machine stalled): drop the debt
                        deadline = now
            elif self.free_running:
                self.free_running = False
            if now >= next_status:
                self._publish_status()
                next_status = now + self.settings.status_period_s
            wake = min(deadline if self.free_running else now + self.settings.grace_s / 2,
                       next_status)
            self._stop.wait(max(0.0, wake - time.monotonic()))

    def _publish_status(self) -> None:
        e = self._edges
        st = m.PlantStatus(k=self.keeper.k_next, free_running=self.free_running,
                           watchdog_tripped=e.tripped, blocks_in=self.blocks_in,
                           stale_dropped=self.keeper.stale,
                           decode_errors=dict(self.link.decode_errors),
                           saturated_legs=e.sat, endstop_legs=e.endstop,
                           **self._take_meters())
        self._pub_status.put(self._out.encode(st))

    def _take_meters(self) -> dict[str, Any]:
        with self._lock:
            out = {"leg_force_n": self._meter_force.tolist(),
                   "leg_current_a": self._meter_current.tolist(),
                   "leg_stroke_m": self._meter_stroke.tolist(),
                   "current_limit_a": self.plant.params.peak_force_n
                   / self.plant.params.kf_nominal_n_a}
            self._meter_force[:] = 0.0
            self._meter_current[:] = 0.0
        return out

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        log.info("plant down: %d drive blocks, %.1f us each on average, %d stale, "
                 "decode errors %s", self.blocks_in,
                 1e6 * self.busy_s / max(self.blocks_in, 1), self.keeper.stale,
                 dict(self.link.decode_errors))
        for ent in (self._sub, self._live, self._queryable):
            try:
                ent.undeclare()
            except Exception:  # closing anyway
                log.debug("undeclare failed", exc_info=True)
        self.link.close()
