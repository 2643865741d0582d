"""Labs and runs with an outside plant (a hardware driver, examples/example_driver.py).

`microvib lab --plant external` starts the router, DAQ, controller and UI but no plant,
prints what a driver needs (endpoint, rig key, the plant role's credentials) and reports
the plant's token as it comes and goes. `microvib run SPEC --connect ENDPOINT --rig-key
KEY` runs on such a lab (or any running lab) through the operator's role `cli`.
"""

from __future__ import annotations

import threading
from dataclasses import replace
from typing import TYPE_CHECKING

from microvib.proto import credentials as cr
from microvib.proto.transport import Link

if TYPE_CHECKING:
    from microvib.master_ui.shell.lab import Lab, LabOptions

PLANT_WAIT_S = "86400"  # the controller waits this long for an outside plant's description


def external_options(opts: LabOptions) -> LabOptions:
    """The lab without the simulated plant; its controller waits for an outside one."""
    env = {"MICROVIB_CONTROLLER_PLANT_INFO_TIMEOUT_S": PLANT_WAIT_S, **opts.extra_env}
    return replace(opts, services=tuple(s for s in opts.services if s != "plant"),
                   extra_env=env)


def driver_env(opts: LabOptions) -> dict[str, str]:
    """The environment a driver on this lab needs (role plant)."""
    path, creds = cr.load(opts.credentials_file)
    return {"MICROVIB_CONNECT": opts.endpoint, "MICROVIB_RIG": opts.rig_key,
            "MICROVIB_USER": "plant", "MICROVIB_PASSWORD": creds["plant"],
            "MICROVIB_LAB_CREDENTIALS": str(path)}


def print_driver_help(opts: LabOptions) -> None:
    env = driver_env(opts)
    print(f"microvib lab: no plant started; waiting for one on "
          f"microvib/{opts.rig_key}/alive/plant. Start your driver with:")
    for key, value in env.items():
        print(f"    export {key}={value}")
    print("microvib lab: run tests with `microvib run SPEC --connect "
          f"{opts.endpoint} --rig-key {opts.rig_key}`", flush=True)


def watch_plant(link: Link, stop: threading.Event, poll_s: float = 0.5) -> threading.Thread:
    """Print when the plant's token appears or goes (a thread, until `stop`)."""
    def loop() -> None:
        present = False
        while not stop.wait(poll_s):
            try:
                now = "plant" in link.alive_services(timeout_s=0.5)
            except Exception:  # the session is closing with the lab
                return
            if now != present:
                present = now
                print(f"microvib lab: plant {'connected' if now else 'gone'}", flush=True)

    thread = threading.Thread(target=loop, name="watch-plant", daemon=True)
    thread.start()
    return thread


def start_watch(lab: Lab) -> None:
    """For `microvib lab`: print the driver's environment and follow the plant."""
    print_driver_help(lab.opts)
    if lab._supervisor is not None:
        watch_plant(lab._supervisor, lab._stopping)
