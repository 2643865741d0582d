"""Shared tools of the reliability tests: a lab with an observer, process faults by pid, a
link-cutting TCP proxy, and readers of emulated time in the data.

Emulated-time claims are read from the messages (tick stamps of blocks, events, run
documents), never from the wall clock; wall clocks only bound the waits.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import threading
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np

from microvib.master_ui.shell.lab import Lab, LabOptions, service_argv, service_env
from microvib.proto import messages as m
from microvib.proto.codec import Codec
from microvib.proto.transport import send_command
from tests.conftest import free_port, wait_for

S = m.SCHEMA_VERSION
FS = m.TICK_RATE_HZ
BUSY = frozenset({"IDENTIFYING", "RAMP_UP", "RUNNING", "RAMP_DOWN", "JOGGING"})
# What each observed topic carries (name -> (key attribute or events source, type)).
TOPICS: dict[str, tuple[str, Any]] = {
    "drive": ("drive", m.DriveBlock), "sensors": ("sensors", m.SensorBlock),
    "accel6": ("accel6", m.Accel6Block), "status": ("controller_status", m.ControllerStatus),
    "events": ("controller_events", m.Event), "run": ("controller_run", m.RunDoc),
    "results": ("controller_results", m.ResultsMsg), "frf": ("controller_frf", m.FrfMsg),
    "plant_status": ("plant_status", m.PlantStatus), "daq_status": ("daq_status", m.DaqStatus),
    "plant_events": ("plant", m.Event), "daq_events": ("daq", m.Event),
}


class Observer:
    """Every message of the lab's topics, in arrival order, behind one lock."""

    def __init__(self, lab: Lab) -> None:
        assert lab.link is not None
        link = lab.link
        self.lock = threading.Lock()
        self.data: dict[str, list[Any]] = {name: [] for name in TOPICS}
        self.subs = []
        for name, (attr, type_) in TOPICS.items():
            key = link.keys.events(attr) if name.endswith("_events") else getattr(link.keys,
                                                                                   attr)
            self.subs.append(link.subscribe(key, Codec(type_), self._adder(name)))

    def _adder(self, name: str):
        def add(msg: Any) -> None:
            with self.lock:
                self.data[name].append(msg)
        return add

    def get(self, name: str) -> list[Any]:
        with self.lock:
            return list(self.data[name])

    def count(self, name: str) -> int:
        with self.lock:
            return len(self.data[name])

    def last(self, name: str) -> Any:
        with self.lock:
            return self.data[name][-1] if self.data[name] else None

    def since(self, name: str, n: int) -> list[Any]:
        with self.lock:
            return list(self.data[name][n:])

    def status(self) -> m.ControllerStatus | None:
        return self.last("status")

    def wait_state(self, states: set[str] | frozenset[str], timeout_s: float,
                   after: int = 0) -> m.ControllerStatus:
        def ok() -> m.ControllerStatus | None:
            for st in reversed(self.since("status", after)):
                return st if st.sequencer_state in states else None
            return None
        return wait_for(ok, timeout_s, f"controller state in {sorted(states)}")

    def wait_op(self, timeout_s: float = 30.0) -> m.ControllerStatus:
        return wait_for(lambda: (st := self.status()) is not None and st.io_state == "OP"
                        and st.sequencer_state not in BUSY and st, timeout_s, "controller OP")

    def events_of(self, name: str, kind: str, after: int = 0) -> list[m.Event]:
        return [e for e in self.since(name, after) if e.kind == kind]

    def close(self) -> None:
        for sub in self.subs:
            with suppress(Exception):  # the session may be closing
                sub.undeclare()


def lab_options(tmp_path: Path, name: str, *, pace: str = "fast", block_ticks: int | None = 50,
                services: tuple[str, ...] = ("plant", "daq", "controller"),
                env: dict[str, str] | None = None, **kw: Any) -> LabOptions:
    """A private lab: free ports, a rig key unique to this test, logs under tmp_path."""
    extra = dict(env or {})
    if block_ticks is not None:
        extra["MICROVIB_CONTROLLER_BLOCK_TICKS"] = str(block_ticks)
    return LabOptions(port=free_port(), rig_key=f"rel{name}{os.getpid()}", pace=pace,
                      ui_port=free_port(), log_dir=tmp_path / f"logs-{name}",
                      recordings_dir=str(tmp_path / f"runs-{name}"), services=services,
                      extra_env=extra, **kw)


@contextmanager
def running_lab(opts: LabOptions) -> Iterator[tuple[Lab, Observer]]:
    """A started lab with an observer; every child ended by pid on the way out."""
    lab = Lab(opts)
    extra: list[subprocess.Popen[bytes]] = []
    lab.extra_children = extra  # type: ignore[attr-defined]
    try:
        lab.start()
        obs = Observer(lab)
        try:
            yield lab, obs
        finally:
            obs.close()
    finally:
        for proc in extra:
            _end(proc)
        lab.stop(grace_s=3.0)


def _end(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=3.0)


def kill(lab: Lab, name: str, sig: int = signal.SIGKILL) -> None:
    """Send sig to one service by pid; a killed child leaves the supervisor's table."""
    proc = lab.children[name]
    os.kill(proc.pid, sig)
    if sig == signal.SIGKILL:
        proc.wait(timeout=10)
        del lab.children[name]
        lab.extra_children.append(proc)  # type: ignore[attr-defined]


def respawn(lab: Lab, name: str, env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
    """Start a new process of service `name` for the same rig key (the lab's entry point)."""
    assert lab.opts.log_dir is not None
    log = open(lab.opts.log_dir / f"{name}-respawn.log", "ab")  # noqa: SIM115
    full_env = {**service_env(name, lab.opts), **(env or {})}
    proc = subprocess.Popen(service_argv(name, lab.opts), env=full_env, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    log.close()
    lab.children[name] = proc
    return proc


def command(lab: Lab, cmd: Any, timeout_s: float = 10.0) -> m.CmdReply:
    assert lab.link is not None
    return send_command(lab.link, cmd, timeout_s)


def jog(lab: Lab, duration_s: float, leg: int = 2, freq_hz: float = 7.0,
        amplitude_n: float = 2.0) -> m.CmdReply:
    reply = command(lab, m.Jog(schema=S, leg=leg, freq_hz=freq_hz, amplitude_n=amplitude_n,
                               duration_s=duration_s))
    assert reply.ok, reply
    return reply


def end_tick(blocks: list[Any]) -> int:
    """The tick after the last of `blocks` (k0 + n_ticks of the latest one)."""
    return max(b.k0 + b.n_ticks for b in blocks)


def applied(block: m.SensorBlock) -> np.ndarray:
    return np.frombuffer(block.force_applied_n, "<f8").reshape(block.n_ticks, 6)


def force(block: m.DriveBlock) -> np.ndarray:
    return np.frombuffer(block.force_n, "<f8").reshape(block.n_ticks, 6)


def first_zero_tick(blocks: list[m.SensorBlock], threshold_n: float) -> int | None:
    """The first tick from which every later applied force stays below threshold_n."""
    ticks = np.concatenate([np.arange(b.k0, b.k0 + b.n_ticks) for b in blocks])
    f = np.abs(np.concatenate([applied(b) for b in blocks])).max(axis=1)
    over = np.flatnonzero(f >= threshold_n)
    if over.size == 0:
        return int(ticks[0])
    if over[-1] + 1 >= ticks.size:
        return None
    return int(ticks[over[-1] + 1])


class LinkCutter:
    """A TCP proxy between one service and the router, whose link the test can cut.

    cut(): every connection through it stops moving bytes (nobody reads, so nothing is
    lost and nothing is reset: a link that went down) and new connections are refused;
    restore(): bytes move again and connections are accepted. Zenoh notices a cut only by
    its lease (no keep-alives), as with a pulled cable.
    """

    def __init__(self, upstream_port: int) -> None:
        self.upstream = ("127.0.0.1", upstream_port)
        self.port = free_port()
        self._server = socket.create_server(("127.0.0.1", self.port))
        self._open = threading.Event()
        self._open.set()
        self._stop = threading.Event()
        self._conns: list[socket.socket] = []
        self._lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def cut(self) -> None:
        self._open.clear()

    def restore(self) -> None:
        self._open.set()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self._server.accept()
            except OSError:
                return
            if not self._open.is_set():
                client.close()  # link down: nothing gets through
                continue
            try:
                up = socket.create_connection(self.upstream, timeout=2.0)
            except OSError:
                client.close()
                continue
            up.settimeout(None)
            with self._lock:
                self._conns += [client, up]
            for a, b in ((client, up), (up, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        try:
            while not self._stop.is_set():
                self._open.wait()
                data = src.recv(65536)
                if not data:
                    break
                self._open.wait()  # a cut while this chunk was read: hold it
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                with suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)

    def close(self) -> None:
        self._stop.set()
        self._open.set()
        self._server.close()
        with self._lock:
            for s in self._conns:
                s.close()
