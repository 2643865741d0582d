"""Plant implementations under test, each started once per module behind its own router.

Implementations: the simulated plant (`python -m microvib.plant_sim`), the minimal one
(`python -m microvib.plant_sim.shell.minimal_plant`) and the kit's example driver
(`examples/example_driver.py`). A plant that is already running (a hardware driver) is
tested instead when MICROVIB_CONFORMANCE_RIG (its rig key) and MICROVIB_CONFORMANCE_CONNECT
(its router) are set: then nothing is started. That plant must run on a rig key of its own
(the suite acts as the controller: never point it at a lab whose controller runs) and the
router must know the suite's roles `controller` and `cli` (MICROVIB_LAB_CREDENTIALS: the
file the lab prints; the bundled development file by default).

Profiles: fast (default) for simulators; `--realtime` (or MICROVIB_CONFORMANCE_REALTIME=1)
for hardware: every drive block is a realtime one, fast blocks must be refused, and the
suite's own plants run the example driver in realtime pacing.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from microvib.proto.credentials import role_env
from tests.conformance.harness import Harness
from tests.conftest import REPO, Processes, free_port, wait_for

IMPLS = {
    "sim": [sys.executable, "-m", "microvib.plant_sim"],
    "minimal": [sys.executable, "-m", "microvib.plant_sim.shell.minimal_plant"],
    "example": [sys.executable, str(REPO / "examples" / "example_driver.py")],
}
REALTIME_IMPLS = {"example-rt": [*IMPLS["example"], "--realtime"]}
EXTERNAL = os.environ.get("MICROVIB_CONFORMANCE_RIG")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--realtime", action="store_true",
                     help="conformance: the hardware profile (realtime drive blocks only)")


def realtime_profile(config: pytest.Config) -> bool:
    return bool(config.getoption("--realtime", default=False)) or \
        os.environ.get("MICROVIB_CONFORMANCE_REALTIME", "") == "1"


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "plant" in metafunc.fixturenames:
        impls = REALTIME_IMPLS if realtime_profile(metafunc.config) else IMPLS
        metafunc.parametrize("plant", ["external"] if EXTERNAL else list(impls),
                             indirect=True, scope="module")


@pytest.fixture(scope="module")
def plant(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
          ) -> Iterator[Harness]:
    """A Harness connected to one running plant implementation."""
    if request.param == "external":
        h = Harness(os.environ["MICROVIB_CONFORMANCE_CONNECT"], EXTERNAL or "",
                    realtime_profile(request.config))
        try:
            yield h
        finally:
            h.close()
        return
    procs = Processes(Path(tmp_path_factory.mktemp(f"conf-{request.param}")))
    try:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        router = procs.start([sys.executable, "-m", "microvib.router", "--listen", endpoint],
                             "router")
        wait_for(lambda: "router ready" in procs.log_text("router") or router.poll() is not None,
                 15.0, "router start")
        rig = f"conf{request.param}{os.getpid() % 10000}"
        proc = procs.start({**IMPLS, **REALTIME_IMPLS}[request.param], "plant",
                           env={"MICROVIB_CONNECT": endpoint, "MICROVIB_RIG": rig,
                                **role_env("plant")})
        h = Harness(endpoint, rig, request.param in REALTIME_IMPLS)
        try:
            h.info(timeout_s=60.0)  # a cold numba cache compiles first
            assert proc.poll() is None, procs.log_text("plant")
            yield h
        finally:
            h.close()
            print(procs.log_text("plant")[-3000:])
    finally:
        procs.stop_all()
