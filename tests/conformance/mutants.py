"""Deliberately broken drivers: the minimal plant on the kit (the example's table for the
end stops, which need a declared model) with one rule of the contract broken each.
tests/conformance/test_mutants.py proves the suite catches every one.

Run: python -m tests.conformance.mutants NAME (env as for any plant). NAMES lists them.
"""

from __future__ import annotations

import importlib.util
import sys
import threading
import time

import numpy as np

from microvib.driver import Driver, Step
from microvib.driver.rules import SafeLatch, TickKeeper, Watchdog
from microvib.plant_sim.shell.minimal_plant import FreeBody
from microvib.proto.settings import Frozen, LinkSettings, load_settings
from microvib.proto.transport import Link
from tests.conftest import REPO


class _NoRampNoReport(FreeBody):
    """Flags its watchdog trip, holds the force, reports no applied force."""

    def step(self, force_n: np.ndarray) -> Step:
        return Step(super().step(force_n).volts)


class _Holds(Watchdog):
    def free(self, n_ticks: int) -> np.ndarray:
        self.idle += n_ticks
        return np.tile(self.held, (n_ticks, 1))


class _ZeroVolts(FreeBody):
    def step(self, force_n: np.ndarray) -> Step:
        return Step(np.zeros((force_n.shape[0], 12)), force_applied_n=force_n)


class _SamplesAfter(FreeBody):
    """Sample k taken after tick k's command acted."""

    def step(self, force_n: np.ndarray) -> Step:
        return Step(force_n @ self.volts_per_n, force_applied_n=force_n)


class _Late(FreeBody):
    def step(self, force_n: np.ndarray) -> Step:
        time.sleep(0.15)  # answers held back 150 ms: beyond the rule's 60 ms with margin
        return super().step(force_n)


def _example_table() -> type:
    """The example driver's device (examples/ is not a package)."""
    spec = importlib.util.spec_from_file_location("example_driver",
                                                  REPO / "examples" / "example_driver.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.SuspendedTable


def _blind_to_endstops() -> object:
    """The example's table (a declared model, end stops within reach), never flagging them."""

    class Blind(_example_table()):  # type: ignore[misc]
        def step(self, force_n: np.ndarray) -> Step:
            res = super().step(force_n)
            res.endstop_legs = 0
            return res

    return Blind()


class _IgnoresTrip(TickKeeper):
    def on_drive(self, epoch: int, k0: int, *, tripped: bool, realtime: bool,  # type: ignore[override]
                 session: int = 0):
        return super().on_drive(epoch, k0, tripped=False, realtime=realtime, session=session)


class _NoLatch(SafeLatch):
    """Lets the legs be driven again by any block after a trip."""

    def admit(self, session: int, motion: int) -> bool:
        self.latched = False
        return True


class _Blind(Driver):
    """Never learns that the controller is gone (does not watch its token)."""

    def _on_presence(self, sample: object) -> None:  # type: ignore[override]
        pass


def build(name: str, link: Link) -> Driver:
    """The mutant `name` serving on `link`."""
    device = {"no-ramp": _NoRampNoReport, "zero-volts": _ZeroVolts,
              "sampling-order": _SamplesAfter, "late-blocks": _Late,
              "blind-to-endstops": _blind_to_endstops}.get(name, FreeBody)()
    driver = (_Blind if name == "blind-to-controller" else Driver)(device, link)
    core = driver.core
    if name == "blind-to-controller":
        driver.controller_alive = True
    elif name == "no-ramp":
        core.watchdog = _Holds(core.watchdog.hold_ticks, core.watchdog.ramp_ticks)
    elif name == "applies-after-trip":
        core.keeper = _IgnoresTrip()
    elif name == "no-latch":
        core.latch = _NoLatch()
    return driver


NAMES = ("no-ramp", "zero-volts", "sampling-order", "late-blocks", "applies-after-trip",
         "blind-to-controller", "no-latch", "blind-to-endstops")


def main(argv: list[str]) -> int:
    import signal

    class Settings(Frozen):
        link: LinkSettings = LinkSettings()

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with Link(load_settings(Settings, None, "MICROVIB_MUTANT_").link, "plant",
              announce=False) as link:
        driver = build(argv[0], link)
        driver.run(stop)
        driver.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
