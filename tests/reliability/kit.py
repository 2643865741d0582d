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
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from microvib.master_ui.shell.lab import Lab, LabOptions, service_argv, service_env
from microvib.proto import messages as m
from microvib.proto.codec import Codec
from microvib.proto.settings import LinkSettings
from microvib.proto.transport import client_config, send_command
from tests.conftest import free_port, wait_for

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

    def __init__(self, lab: Lab, topics: tuple[str, ...] | None = None) -> None:
        assert lab.link is not None
        link = lab.link
        self.lock = threading.Lock()
        self.data: dict[str, list[Any]] = {name: [] for name in TOPICS}
        self.subs = []
        for name, (attr, type_) in TOPICS.items():
            if topics is not None and name not in topics:
                continue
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
        """The controller at rest with its outputs enabled (OP; IDLE, READY or DONE)."""
        return wait_for(lambda: (st := self.status()) is not None and st.io_state == "OP"
                        and st.sequencer_state in ("IDLE", "READY", "DONE") and st,
                        timeout_s, "controller OP at rest")

    def events_of(self, name: str, kind: str, after: int = 0) -> list[m.Event]:
        return [e for e in self.since(name, after) if e.kind == kind]

    def close(self) -> None:
        for sub in self.subs:
            with suppress(Exception):  # the session may be closing
                sub.undeclare()


def lab_options(tmp_path: Path, name: str, *, pace: str = "fast", block_ticks: int | None = None,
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
def running_lab(opts: LabOptions, topics: tuple[str, ...] | None = None
                ) -> Iterator[tuple[Lab, Observer]]:
    """A started lab with an observer; every child ended by pid on the way out."""
    lab = Lab(opts)
    extra: list[subprocess.Popen[bytes]] = []
    lab.extra_children = extra  # type: ignore[attr-defined]
    try:
        lab.start()
        obs = Observer(lab, topics)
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
    full_env = {**service_env(name, lab.opts), **(env or {})}  # with its role's credentials
    proc = subprocess.Popen(service_argv(name, lab.opts), env=full_env, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    log.close()
    lab.children[name] = proc
    return proc


def role_settings(lab: Lab, role: str) -> LinkSettings:
    """Link settings that authenticate as `role` with the lab's credentials (if any)."""
    try:
        from microvib.proto import credentials as cr
        from microvib.proto.settings import link_settings
    except ImportError:  # a tree without authentication
        return LinkSettings(rig=lab.opts.rig_key, connect=[lab.opts.endpoint])
    creds = cr.load(getattr(lab.opts, "credentials_file", None))[1]
    return link_settings(role, lab.opts.rig_key, [lab.opts.endpoint], creds)


def raw_session(lab: Lab, role: str) -> zenoh.Session:
    """A session as `role` without any liveliness token (an injector must not look like a
    service: the plant would take a second controller token's end for its master's)."""
    return zenoh.open(client_config(role_settings(lab, role)))


def command(lab: Lab, cmd: Any, timeout_s: float = 10.0) -> m.CmdReply:
    assert lab.link is not None
    return send_command(lab.link, cmd, timeout_s)


def jog(lab: Lab, duration_s: float, leg: int = 2, freq_hz: float = 7.0,
        amplitude_n: float = 2.0) -> m.CmdReply:
    reply = command(lab, m.Jog(leg=leg, freq_hz=freq_hz, amplitude_n=amplitude_n,
                               duration_s=duration_s))
    assert reply.ok, reply
    return reply


def end_tick(blocks: list[Any]) -> int:
    """The tick after the last of `blocks` (k0 + n_ticks of the latest one)."""
    return max(b.k0 + b.n_ticks for b in blocks)


def applied(block: m.SensorBlock) -> np.ndarray:
    return block.force_applied_n_array()


def force(block: m.DriveBlock) -> np.ndarray:
    return block.force_n_array()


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
    """A TCP proxy process between one service and the router, whose link the test cuts.

    cut() stops the proxy process (SIGSTOP): bytes stop moving in both directions, nothing
    is lost or reset, as with a link that went down; Zenoh notices only by its lease.
    restore() lets it go on (SIGCONT). A process of its own, so that the test's observer
    never slows the link down.
    """

    def __init__(self, upstream_port: int, log_dir: Path) -> None:
        self.port = free_port()
        log = open(log_dir / "proxy.log", "wb")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tests.reliability.proxy", str(self.port),
             str(upstream_port)], stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True, cwd=Path(__file__).resolve().parents[2])
        log.close()
        wait_for(lambda: _port_open(self.port) or self.proc.poll() is not None, 10,
                 "the proxy to listen")
        assert self.proc.poll() is None

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def cut(self) -> None:
        os.kill(self.proc.pid, signal.SIGSTOP)

    def restore(self) -> None:
        os.kill(self.proc.pid, signal.SIGCONT)

    def close(self) -> None:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGCONT)
            _end(self.proc)


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def run_paper_table5(work: Path) -> tuple[dict[str, Any], list[Path]]:
    """`microvib run paper-table5 --pace fast --json` in `work` (made if missing): the
    results JSON and the run files, sorted."""
    import json

    work.mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k != "MICROVIB_DAQ_RECORDINGS_DIR"}
    p = subprocess.run([sys.executable, "-m", "microvib", "run", "paper-table5", "--pace",
                        "fast", "--json", "results.json", "--quiet"], cwd=work, env=env,
                       capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr
    return json.loads((work / "results.json").read_text()), sorted((work / "runs").glob("*.h5"))
