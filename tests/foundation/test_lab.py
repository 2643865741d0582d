"""`microvib lab`: six processes (router, four services, the ADS server) alive within 10 s,
and Ctrl-C leaves none behind."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import Processes, free_port, wait_for

pytestmark = pytest.mark.integration


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie still answers kill(0); it is gone for our purposes once reaped or defunct.
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def _start_lab(procs: Processes, tmp_path: Path, *extra: str) -> subprocess.Popen[bytes]:
    argv = [sys.executable, "-m", "microvib", "lab", "--pace", "fast", "--port",
            str(free_port()), "--ui-port", str(free_port()), "--rig-key", "labtest",
            "--log-dir", str(tmp_path / "logs"), "--ads-port", str(free_port()), *extra]
    return procs.start(argv, "lab", env={"MICROVIB_DAQ_RECORDINGS_DIR": str(tmp_path / "runs")})


def _child_pids(procs: Processes) -> dict[str, int]:
    text = procs.log_text("lab")
    line = re.search(r"pids (.*)", text)
    assert line, text
    return {k: int(v) for k, v in (kv.split("=") for kv in line.group(1).split())}


def test_lab_starts_five_processes_and_ctrl_c_leaves_none(procs: Processes,
                                                          tmp_path: Path) -> None:
    t0 = time.monotonic()
    lab = _start_lab(procs, tmp_path)
    wait_for(lambda: "all services alive" in procs.log_text("lab") or lab.poll() is not None,
             10.0, "all five processes alive")
    assert lab.poll() is None, procs.log_text("lab")
    assert time.monotonic() - t0 < 10.0
    pids = _child_pids(procs)
    assert set(pids) == {"router", "plant", "daq", "controller", "ui", "ads"}
    assert all(_alive(p) for p in pids.values())
    lab.send_signal(signal.SIGINT)
    assert lab.wait(timeout=20) == 0
    wait_for(lambda: not any(_alive(p) for p in pids.values()), 10.0, "children gone")


def test_a_dying_child_ends_the_lab_non_zero(procs: Processes, tmp_path: Path) -> None:
    lab = _start_lab(procs, tmp_path)
    wait_for(lambda: "all services alive" in procs.log_text("lab") or lab.poll() is not None,
             10.0, "lab up")
    pids = _child_pids(procs)
    os.kill(pids["daq"], signal.SIGKILL)
    assert lab.wait(timeout=20) == 1
    assert "daq exited" in procs.log_text("lab")
    wait_for(lambda: not any(_alive(p) for p in pids.values()), 10.0, "children gone")


def test_a_sigkilled_lab_leaves_no_orphans(procs: Processes, tmp_path: Path) -> None:
    lab = _start_lab(procs, tmp_path)
    wait_for(lambda: "all services alive" in procs.log_text("lab") or lab.poll() is not None,
             10.0, "lab up")
    pids = _child_pids(procs)
    lab.kill()
    lab.wait(timeout=10)
    wait_for(lambda: not any(_alive(p) for p in pids.values()), 15.0, "orphans gone")


def test_busy_router_port_is_a_clear_error(procs: Processes, tmp_path: Path) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        out = subprocess.run([sys.executable, "-m", "microvib.router", "--listen",
                              f"tcp/127.0.0.1:{port}"], capture_output=True, text=True,
                             timeout=30)
    assert out.returncode == 2
    assert f"port {port}" in out.stderr and "busy" in out.stderr


def test_busy_ui_port_names_the_port_and_the_flag(tmp_path: Path) -> None:
    """Before anything starts: which port, and how to choose another (not "ui exited with
    code 2")."""
    import socket

    from microvib.master_ui.shell.lab import Lab, LabOptions

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        lab = Lab(LabOptions(port=free_port(), ui_port=port, log_dir=tmp_path / "logs",
                             services=("plant", "daq", "controller", "ui")))
        with pytest.raises(OSError, match=rf"UI port {port} on 127.0.0.1 is busy.*--ui-port"):
            lab.start()
        lab.stop()
    assert lab.children == {}  # nothing was spawned


def test_a_dead_service_is_reported_with_its_cause_and_log(tmp_path: Path) -> None:
    from microvib.master_ui.shell.lab import ChildDied

    log = tmp_path / "ui.log"
    log.write_text("starting\nmicrovib-ui: cannot listen on 127.0.0.1:8080: [Errno 98] "
                   "Address already in use\n\n")
    msg = str(ChildDied("ui", 2, log))
    assert msg == (f"ui exited with code 2: microvib-ui: cannot listen on 127.0.0.1:8080: "
                   f"[Errno 98] Address already in use; log {log}")
    assert "use --log-dir" in str(ChildDied("ui", 2, None))
