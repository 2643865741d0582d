"""A second, minimal plant: a free rigid body a = M^-1 J^T F behind the same contract.

It exists to show that nothing else changes when the plant does: it shares only
`microvib.proto` with the rest (no plant_sim core), and passes the same conformance suite
(tests/conformance/). Linear, no stiffness, no amplifier, no noise; a hexapod of 6 legs at
+/-55 deg, 30 kg, 4 triaxial accelerometers. Run: python -m microvib.plant_sim.shell.minimal_plant
(env MICROVIB_CONNECT, MICROVIB_RIG as for every service).
"""

from __future__ import annotations

import signal
import threading
import time

import numpy as np
import zenoh

from microvib.proto import messages as m
from microvib.proto.codec import Codec, ProtoError
from microvib.proto.settings import LinkSettings, load_settings
from microvib.proto.transport import Link

S, FS, PEAK_N, WATCHDOG_S, GRACE_S, FREE_B = m.SCHEMA_VERSION, m.TICK_RATE_HZ, 40.0, 0.1, 0.05, 50
SENS = 0.1019716  # V per m/s^2 (1 V/g)


def geometry() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Jacobian (6, 6), sensor positions (12, 3), directions (12, 3)) at home."""
    ang = np.radians([-50, 50, 70, 170, 190, 290])
    top = np.stack([0.12 * np.cos(ang), 0.12 * np.sin(ang), np.full(6, -0.04)], 1)
    bang = np.radians([-15, 15, 105, 135, 225, 255])
    base = np.stack([0.2 * np.cos(bang), 0.2 * np.sin(bang), np.full(6, -0.22)], 1)
    u = (top - base) / np.linalg.norm(top - base, axis=1)[:, None]
    pos = np.repeat([[0.09, 0.09, 0], [-0.09, 0.09, 0], [-0.09, -0.09, 0], [0.09, -0.09, 0]], 3, 0)
    return np.hstack([u, np.cross(top, u)]), pos, np.tile(np.eye(3), (4, 1))


class MinimalPlant:
    def __init__(self, link: Link) -> None:
        self.link, self.k, self.k_drive, self.seq, self.epoch = link, 0, 0, 0, None
        self.stale, self.n_in = 0, 0
        jac, pos, dirs = geometry()
        mass = np.diag([30.0, 30.0, 30.0, 0.25, 0.25, 0.4])
        gain = np.linalg.solve(mass, jac.T)                       # accel6 per leg force
        self.volts_per_n = (np.hstack([dirs, np.cross(pos, dirs)]) @ gain).T * SENS  # (6, 12)
        self.hold, self.idle, self.last = np.zeros(6), 0, time.monotonic()
        self.realtime, self.master, self.lock = False, False, threading.Lock()
        chans = [m.ChannelInfo(name=f"S{c // 3 + 1}{'xyz'[c % 3]}", position_m=pos[c].tolist(),
                               direction=dirs[c].tolist(), sensitivity_v_per_m_s2=SENS,
                               range_v=10.0, bits=24) for c in range(12)]
        self.info = Codec(m.PlantInfo).encode(m.PlantInfo(
            schema=S, rig=link.settings.rig, kind="minimal", tick_rate_hz=FS, channels=chans,
            limits=m.LegLimits(peak_force_n=PEAK_N, continuous_force_n=15.0, stroke_m=0.002,
                               max_speed_m_s=0.05),
            jacobian=jac.tobytes(), band_hz=[5.0, 300.0], watchdog_s=WATCHDOG_S))
        self.codec, self.out = Codec(m.DriveBlock), Codec(object)
        self.pub = link.publisher(link.keys.sensors)
        self.status = link.publisher(link.keys.plant_status)
        s = link.session
        self.ents = [s.declare_queryable(link.keys.plant_info, self.on_info),
                     s.liveliness().declare_subscriber(link.keys.alive("controller"),
                                                       self.on_master, history=True),
                     s.declare_subscriber(link.keys.drive, self.on_drive)]

    def on_info(self, q: zenoh.Query) -> None:
        q.reply(self.link.keys.plant_info, self.info)
        q.drop()

    def on_master(self, sample: zenoh.Sample) -> None:
        self.master = sample.kind == zenoh.SampleKind.PUT

    def on_drive(self, sample: zenoh.Sample) -> None:
        try:
            b = self.codec.decode(sample.payload.to_bytes())
        except ProtoError as exc:
            self.link.count_error(self.link.keys.drive, exc)
            return
        with self.lock:
            self.last, self.realtime = time.monotonic(), b.realtime
            self.n_in += 1
            tripped = self.idle > WATCHDOG_S * FS
            if self.epoch is None or b.epoch > self.epoch:  # a (re)started master: its clock
                self.epoch, self.k_drive, tripped = b.epoch, b.k0, False
            held_up = tripped and (not b.realtime or b.k0 < self.k)  # older than the trip
            if b.epoch < self.epoch or b.k0 < self.k_drive or held_up:  # stale: never apply
                self.stale += 1
                return
            self.k = b.k0              # the master's clock wins over free-run ticks
            self.step(np.frombuffer(b.force_n).reshape(b.n_ticks, 6), True)

    def step(self, force: np.ndarray, fresh: bool) -> None:
        n = force.shape[0]
        if fresh:
            self.idle, self.hold = 0, force[-1].copy()
        t = np.arange(1, n + 1) + self.idle
        scale = 1.0 if fresh else np.clip(1 - (t - WATCHDOG_S * FS) / (0.05 * FS), 0, 1)[:, None]
        if not fresh:
            self.idle += n
            force = scale * self.hold
        clipped = np.clip(np.nan_to_num(force), -PEAK_N, PEAK_N)
        sat = int(np.bitwise_or.reduce((np.abs(force) > PEAK_N).any(0) << np.arange(6)))
        msg = m.SensorBlock(schema=S, seq=self.seq, k0=self.k, n_ticks=n, n_channels=12,
                            volts=(clipped @ self.volts_per_n).tobytes(),
                            force_applied_n=clipped.tobytes(), saturated_legs=sat,
                            watchdog_tripped=self.idle > WATCHDOG_S * FS, free_running=not fresh,
                            drive_epoch=self.epoch or 0)
        self.pub.put(self.out.encode(msg))
        self.seq, self.k = self.seq + 1, self.k + n
        if fresh:
            self.k_drive = self.k

    def run(self, stop: threading.Event) -> None:
        n = 0
        while not stop.wait(FREE_B / FS):  # free-run at about real time when the master is gone
            with self.lock:
                if self.epoch is not None and time.monotonic() - self.last > GRACE_S and (
                        self.realtime or not self.master):
                    self.step(np.zeros((FREE_B, 6)), False)
            n += 1
            if n % 20:
                continue
            self.status.put(self.out.encode(m.PlantStatus(
                schema=S, k=self.k, free_running=time.monotonic() - self.last > GRACE_S,
                watchdog_tripped=self.idle > WATCHDOG_S * FS, blocks_in=self.n_in,
                stale_dropped=self.stale, decode_errors=dict(self.link.decode_errors))))


def main() -> int:
    from microvib.proto.settings import Frozen

    class Settings(Frozen):
        link: LinkSettings = LinkSettings()

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with Link(load_settings(Settings, None, "MICROVIB_MINIMAL_").link, "plant") as link:
        MinimalPlant(link).run(stop)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
