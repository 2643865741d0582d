"""microvib.driver: the kit a plant driver (hardware or simulated) is written on.

A driver author writes a `Device` (`describe()` and `step(force_n) -> volts`) and calls
`serve(device)`; the kit does the contract's plumbing (kit.py) by its rules (rules.py).
See services/plant_sim/DRIVER_GUIDE.md and examples/example_driver.py.

The kit is its own package beside proto/ (import mapping in setup.py), not part of the
contract: proto/ is what every service shares; the kit is threads, a session and the plant
side's rules, which only a plant needs. It imports only microvib.proto.
"""

from __future__ import annotations

import logging
import signal
import threading

from microvib.driver.core import PlantCore
from microvib.driver.kit import Device, Driver, DriverConfig, Pacing, Step
from microvib.driver.rules import EVENT_FIELDS
from microvib.proto import realtime as rt
from microvib.proto.settings import Frozen, LinkSettings, load_settings
from microvib.proto.transport import Link

__all__ = ["EVENT_FIELDS", "Device", "Driver", "DriverConfig", "Pacing", "PlantCore", "Step",
           "serve"]


class _Settings(Frozen):
    link: LinkSettings = LinkSettings()
    # SCHED_FIFO at the plant's priority, locked memory, 1 ns timer slack: for a driver
    # that serves realtime pacing only, or when the lab asks (MICROVIB_REALTIME=1)
    realtime: rt.RealtimeSettings = rt.RealtimeSettings()


def serve(device: Device, cfg: DriverConfig | None = None, env_prefix: str = "MICROVIB_DRIVER_",
          stop: threading.Event | None = None) -> int:
    """Run `device` behind the contract until SIGINT/SIGTERM (or `stop`): the session from
    MICROVIB_CONNECT, MICROVIB_RIG, MICROVIB_USER and MICROVIB_PASSWORD (role plant)."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    settings = load_settings(_Settings, None, env_prefix)
    pacing = (cfg or DriverConfig()).pacing
    log = logging.getLogger("microvib.driver")
    if rt.wanted(settings.realtime, realtime_run=pacing == "realtime"):
        log.info("%s", rt.apply(settings.realtime, "plant").summary())  # before the
        # session opens: its threads (the drive callbacks) inherit the scheduling
    with Link(settings.link, "plant", announce=False) as link:
        driver = Driver(device, link, cfg)
        log.info(
            "plant %s (%s) up on rig %s, pacing %s", driver.info.kind,
            type(device).__name__, link.settings.rig, driver.cfg.pacing)
        try:
            driver.run(stop)
        finally:
            driver.close()
    return 0
