"""Shared fixtures: free loopback ports, the embedded router, and child processes that are
always ended by pid, whether the test passes or fails."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from microvib.plant_sim.shell import numba_cache
from microvib.polling import wait_for  # tests import it from here too

numba_cache.check()  # as the plant's entry point does, before tests load its kernels

REPO = Path(__file__).resolve().parent.parent


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Processes:
    """Child processes started by one test; `stop_all` ends each by pid (TERM, then KILL)."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.children: list[subprocess.Popen[bytes]] = []

    def start(self, argv: list[str], name: str, env: dict[str, str] | None = None
              ) -> subprocess.Popen[bytes]:
        log = open(self.log_dir / f"{name}.log", "wb")  # noqa: SIM115 (lives with the child)
        full_env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=full_env,
                                start_new_session=True)
        self.children.append(proc)
        return proc

    def log_text(self, name: str) -> str:
        path = self.log_dir / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def stop(self, proc: subprocess.Popen[bytes], timeout_s: float = 5.0) -> None:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=timeout_s)

    def stop_all(self) -> None:
        for proc in reversed(self.children):
            with contextlib.suppress(ProcessLookupError, subprocess.TimeoutExpired):
                self.stop(proc)


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Processes]:
    p = Processes(tmp_path)
    try:
        yield p
    finally:
        p.stop_all()




@pytest.fixture
def router(procs: Processes) -> str:
    """A fresh embedded router on a free loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = procs.start([sys.executable, "-m", "microvib.router", "--listen", endpoint], "router")
    wait_for(lambda: "router ready" in procs.log_text("router") or proc.poll() is not None,
             15.0, "router start")
    assert proc.poll() is None, procs.log_text("router")
    return endpoint


@pytest.fixture
def rig_name(request: pytest.FixtureRequest) -> str:
    """A rig key unique to this test, so concurrent tests never share traffic."""
    return "t" + str(abs(hash(request.node.nodeid)) % 10**8)
