"""Plant implementations under test, each started once per module behind its own router.

Implementations: the simulated plant (`python -m microvib.plant_sim`) and the minimal one
(`python -m microvib.plant_sim.shell.minimal_plant`). A plant that is already running (a
hardware driver) is tested instead when MICROVIB_CONFORMANCE_RIG (its rig key) and
MICROVIB_CONFORMANCE_CONNECT (its router) are set: then nothing is started.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from microvib.credentials import role_env
from tests.conformance.harness import Harness
from tests.conftest import Processes, free_port, wait_for

IMPLS = {
    "sim": [sys.executable, "-m", "microvib.plant_sim"],
    "minimal": [sys.executable, "-m", "microvib.plant_sim.shell.minimal_plant"],
}
EXTERNAL = os.environ.get("MICROVIB_CONFORMANCE_RIG")


def _params() -> list[str]:
    return ["external"] if EXTERNAL else list(IMPLS)


@pytest.fixture(scope="module", params=_params())
def plant(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
          ) -> Iterator[Harness]:
    """A Harness connected to one running plant implementation."""
    if request.param == "external":
        h = Harness(os.environ["MICROVIB_CONFORMANCE_CONNECT"], EXTERNAL or "")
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
        proc = procs.start(IMPLS[request.param], "plant",
                           env={"MICROVIB_CONNECT": endpoint, "MICROVIB_RIG": rig,
                                **role_env("plant")})
        h = Harness(endpoint, rig)
        try:
            h.info(timeout_s=60.0)  # a cold numba cache compiles first
            assert proc.poll() is None, procs.log_text("plant")
            yield h
        finally:
            h.close()
            print(procs.log_text("plant")[-3000:])
    finally:
        procs.stop_all()
