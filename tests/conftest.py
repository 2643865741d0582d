"""Shared fixtures: free loopback ports, the embedded router, and child processes that are
always ended by pid, whether the test passes or fails."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from microvib.plant_sim.shell import numba_cache
from microvib.polling import wait_for  # tests import it from here too

numba_cache.check()  # as the plant's entry point does, before tests load its kernels

REPO = Path(__file__).resolve().parent.parent

# The fast subset is `pytest -m "not integration and not browser"`. A test is integration
# when it starts processes, opens Zenoh sessions or runs the services' cores together on
# the emulated rig (bench_ident.SimLoop: seconds of CPU each): marked by hand or, for the
# shared fixtures below, by using them. The guard in pytest_runtest_protocol makes a test
# that does any of these without the mark fail, so the subset stays what it says.
PROCESS_FIXTURES = frozenset({"procs", "router"})


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if PROCESS_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.integration)


class UnmarkedIntegration(AssertionError):
    """A test outside the integration mark started a process or a Zenoh session."""


@contextlib.contextmanager
def _no_processes_or_sessions(nodeid: str) -> Iterator[None]:
    def refuse(what: str) -> Callable[..., Any]:
        def guard(*args: object, **kwargs: object) -> Any:
            raise UnmarkedIntegration(
                f"{nodeid} {what}: mark it @pytest.mark.integration (tests/conftest.py)")
        return guard

    from microvib.bench_ident import SimLoop  # here: after numba_cache.check()

    popen = subprocess.Popen.__init__

    def python_popen(self: subprocess.Popen[Any], args: Any, *rest: Any, **kw: Any) -> None:
        # Python processes (the services, the CLI) only: libraries run helpers of their own
        # (ctypes.util.find_library runs ldconfig)
        argv0 = args[0] if isinstance(args, list | tuple) else str(args).split()[0]
        if os.path.basename(str(argv0)).startswith(("python", "microvib")):
            refuse("starts a process")()
        popen(self, args, *rest, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(subprocess.Popen, "__init__", python_popen)
    mp.setattr(zenoh, "open", refuse("opens a Zenoh session"))
    mp.setattr(SimLoop, "__init__", refuse("runs the emulated rig (SimLoop)"))
    try:
        yield
    finally:
        mp.undo()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None
                            ) -> Iterator[None]:
    if item.get_closest_marker("integration") or item.get_closest_marker("browser"):
        yield
        return
    with _no_processes_or_sessions(item.nodeid):
        yield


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


# A recorder that fills a 4 MB disk quickly (the full-disk tests).
SMALL_RECORDING = {"chunk_ticks": 500, "buffer_ticks": 2500, "min_free_mb": 0.25,
                   "reserve_mb": 0.25}


@pytest.fixture
def tiny_disk(tmp_path: Path) -> Iterator[Path]:
    """A 4 MB tmpfs, unmounted afterwards (root only)."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mnt = tmp_path / "disk"
    mnt.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)], check=True)
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)
