"""The conformance harness: talks to a plant implementation through the contract alone.

It plays the master (controller): publishes DriveBlocks on plant/drive under a liveliness
token `alive/controller`, and observes plant/sensors, plant/status, plant/events and
plant/info. Nothing here knows how the plant is implemented.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from microvib.proto import messages as m
from microvib.proto.arrays import pack
from microvib.proto.codec import Codec
from microvib.proto.credentials import role_env
from microvib.proto.settings import link_settings
from microvib.proto.transport import Link, query
from tests.conftest import REPO, Processes, free_port, wait_for

FS = m.TICK_RATE_HZ


class Harness:
    """One connection to the plant under test (rig key `rig`, router `endpoint`)."""

    def __init__(self, endpoint: str, rig: str, realtime: bool = False) -> None:
        self.realtime = realtime  # the --realtime profile: every drive block is realtime
        self.put_at: dict[tuple[int, int], float] = {}  # (epoch, k0) -> when it was put
        self.got_at: dict[int, float] = {}  # id(sensor block) -> when it arrived
        # Observer and master authenticate as the roles whose keys they use (config/router.json5).
        self.obs = Link(link_settings("cli", rig, [endpoint]), "conformance")
        self.settings = link_settings("controller", rig, [endpoint])
        self.keys = self.obs.keys
        self.lock = threading.Lock()
        self.sensors: list[m.SensorBlock] = []
        self.status: m.PlantStatus | None = None
        self.events: list[m.Event] = []
        self.subs = [
            self.obs.subscribe(self.keys.sensors, Codec(m.SensorBlock), self._on_sensors),
            self.obs.subscribe(self.keys.plant_status, Codec(m.PlantStatus), self._on_status),
            self.obs.subscribe(self.keys.events("plant"), Codec(m.Event), self.events.append),
        ]
        self.master: Link | None = None
        self.pub = None
        self.codec = Codec(m.DriveBlock)
        if "controller" in self.obs.alive_services():  # the suite drives: never beside one
            self.obs.close()
            raise RuntimeError(f"a controller is live on rig {rig!r}: the conformance suite "
                               "acts as the controller; run the plant on a rig key of its own")
        self.become_master()

    def _on_sensors(self, b: m.SensorBlock) -> None:
        with self.lock:
            self.got_at[id(b)] = time.monotonic()
            self.sensors.append(b)

    def _on_status(self, st: m.PlantStatus) -> None:
        self.status = st

    # --- the master -----------------------------------------------------------------------

    def become_master(self) -> None:
        self.master = Link(self.settings, "controller")
        self.pub = self.master.publisher(self.keys.drive)

    def lose_master(self) -> None:
        """The controller process dies: its liveliness token goes away."""
        assert self.master is not None
        self.master.close()
        self.master, self.pub = None, None

    def put_raw(self, payload: bytes) -> None:
        assert self.pub is not None
        self.pub.put(payload)

    def drive(self, epoch: int, k0: int, force_n: np.ndarray, *, seq: int = 0,
              realtime: bool | None = None, motion: int | None = None) -> None:
        """motion: DriveBlock.motion, by default the epoch (each fresh master begins its own
        motion, which a plant latched after a watchdog trip follows again)."""
        realtime = self.realtime if realtime is None else realtime
        self.put_at[(epoch, k0)] = time.monotonic()
        self.put_raw(self.codec.encode(m.DriveBlock(
            seq=seq, epoch=epoch, k0=k0, n_ticks=force_n.shape[0],
            force_n=pack(force_n), realtime=realtime,
            motion=epoch if motion is None else motion)))

    # --- observations ---------------------------------------------------------------------

    def info(self, timeout_s: float = 20.0) -> m.PlantInfo:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                return Codec(m.PlantInfo).decode(
                    query(self.obs.session, self.keys.plant_info, b"", 1.0))
            except TimeoutError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def answers(self, k0: int, epoch: int) -> list[m.SensorBlock]:
        """Sensor blocks stamped k0 of drive epoch `epoch` that were not free-running."""
        with self.lock:
            return [b for b in self.sensors if b.k0 == k0 and not b.free_running
                    and b.drive_epoch == epoch]

    def since(self, n: int, epoch: int | None = None) -> list[m.SensorBlock]:
        """Sensor blocks from the n-th on; of drive epoch `epoch` only, if given (a plant that
        free-runs after an earlier test's master went quiet stamps that master's epoch)."""
        with self.lock:
            return [b for b in self.sensors[n:] if epoch is None or b.drive_epoch == epoch]

    def count(self) -> int:
        with self.lock:
            return len(self.sensors)

    def run_blocks(self, epoch: int, k0: int, blocks: list[np.ndarray], window: int = 4,
                   timeout_s: float = 20.0, realtime: bool | None = None,
                   motion: int | None = None) -> list[m.SensorBlock]:
        """Send blocks from k0 on with a credit window; the answer to each, in order."""
        ks = np.cumsum([k0] + [b.shape[0] for b in blocks])[:-1]
        deadline = time.monotonic() + timeout_s
        for n, (k, f) in enumerate(zip(ks, blocks, strict=True)):
            while n >= window and not self.answers(int(ks[n - window]), epoch):
                if time.monotonic() > deadline:
                    raise TimeoutError(f"no answer to the block at k0={ks[n - window]}")
                time.sleep(0.001)
            self.drive(epoch, int(k), f, seq=n, realtime=realtime, motion=motion)
        out = []
        for k in ks:
            while not self.answers(int(k), epoch):
                if time.monotonic() > deadline:
                    raise TimeoutError(f"no answer to the block at k0={k}")
                time.sleep(0.001)
            out.append(self.answers(int(k), epoch)[0])
        return out

    def latencies(self, answers: list[m.SensorBlock]) -> np.ndarray:
        """Wall seconds from each answered drive block's put to its answer's arrival."""
        with self.lock:
            return np.array([self.got_at[id(b)] - self.put_at[(b.drive_epoch, b.k0)]
                             for b in answers])

    def close(self) -> None:
        if self.master is not None:
            self.master.close()
        self.obs.close()


@contextmanager
def started_plant(procs: Processes, argv: list[str], tag: str, realtime: bool = False,
                  info_timeout_s: float = 60.0) -> Iterator[Harness]:
    """A router of its own, the plant process `argv` on a rig key of its own (role plant),
    and a Harness on them once the plant describes itself (60 s: a cold numba cache
    compiles first); the processes are procs' to stop."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = procs.start([sys.executable, "-m", "microvib.router", "--listen", endpoint],
                         "router")
    wait_for(lambda: "router ready" in procs.log_text("router") or router.poll() is not None,
             15.0, "router start")
    rig = f"{tag}{os.getpid() % 10000}"
    proc = procs.start(argv, "plant", env={"MICROVIB_CONNECT": endpoint, "MICROVIB_RIG": rig,
                                           "PYTHONPATH": str(REPO), **role_env("plant")})
    h = Harness(endpoint, rig, realtime)
    try:
        h.info(timeout_s=info_timeout_s)
        assert proc.poll() is None, procs.log_text("plant")
        yield h
    finally:
        h.close()
