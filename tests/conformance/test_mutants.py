"""Each deliberately broken driver (mutants.py) fails the conformance check of the rule it
breaks, with a message naming that rule: the suite can catch what it claims to."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from microvib.proto.settings import link_settings
from microvib.proto.transport import Link
from tests.conformance import checks as c
from tests.conformance.harness import Harness, started_plant
from tests.conftest import Processes

pytestmark = pytest.mark.integration

CASES: dict[str, tuple[Callable[[Harness], None], str]] = {
    "no-ramp": (c.realtime_stop, "watchdog-ramp"),
    "zero-volts": (c.sensor_response, "sensor-response"),
    "sampling-order": (c.sampling_order, "sampling-order"),
    "late-blocks": (lambda h: c.one_answer_per_block(h, 50), "answer-latency"),
    "applies-after-trip": (c.master_lost, "stale-after-trip"),
    "blind-to-controller": (c.master_lost, "watchdog-free-run"),
    "no-latch": (c.realtime_stop, "safe-latch"),
    "blind-to-endstops": (c.endstops, "endstop-flags"),
}


@pytest.fixture
def mutant(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Harness]:
    procs = Processes(tmp_path)
    try:
        with started_plant(procs, [sys.executable, "-m", "tests.conformance.mutants",
                                   request.param], "mutant", info_timeout_s=30.0) as h:
            yield h
    finally:
        procs.stop_all()


@pytest.mark.parametrize("mutant", list(CASES), indirect=True)
def test_the_broken_rule_is_named(mutant: Harness, request: pytest.FixtureRequest) -> None:
    check, rule = CASES[request.node.callspec.params["mutant"]]
    with pytest.raises(AssertionError, match=rf"^\[{rule}\]") as err:
        check(mutant)
    print(f"{request.node.callspec.params['mutant']}: {err.value}")


def test_the_suite_refuses_a_rig_with_a_live_controller(router: str) -> None:
    """The suite acts as the controller: it must not drive a plant a live one drives."""
    live = Link(link_settings("controller", "busyrig", [router]), "controller")
    try:
        with pytest.raises(RuntimeError, match="a controller is live on rig 'busyrig'"):
            Harness(router, "busyrig")
    finally:
        live.close()
