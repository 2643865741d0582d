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

from tests.conformance.harness import Harness, started_plant
from tests.conftest import REPO, Processes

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
        with started_plant(procs, {**IMPLS, **REALTIME_IMPLS}[request.param],
                           f"conf{request.param}", request.param in REALTIME_IMPLS) as h:
            try:
                yield h
            finally:
                print(procs.log_text("plant")[-3000:])
    finally:
        procs.stop_all()
