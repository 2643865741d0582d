"""`microvib-plant`: the simulated rig (hexapod, actuators, accelerometers) on Zenoh.

Exit codes: 0 after SIGTERM/SIGINT, 2 bad settings or an invalid rig file.
Options override the settings file (`--config`, env MICROVIB_PLANT_CONFIG), which overrides
the environment (MICROVIB_PLANT_<FIELD>, MICROVIB_CONNECT, MICROVIB_RIG).
"""

from __future__ import annotations

import argparse
import gc
import logging
import os
import signal
import sys

from microvib.plant_sim.shell import numba_cache
from microvib.proto.arguments import add_link_args, add_rig_file, link_overrides

numba_cache.check()  # before any kernel of the core loads its on-disk cache


def _parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="microvib-plant", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", help="settings TOML (env MICROVIB_PLANT_CONFIG)")
    add_rig_file(p)
    p.add_argument("--model", choices=["nonlinear", "linear", "passthrough"])
    add_link_args(p)
    p.add_argument("--warmup", action="store_true",
                   help="compile the numba kernels into the cache and exit")
    p.add_argument("--log-level", default="INFO")
    return p.parse_args(argv)


def _warmup() -> int:
    import numpy as np

    from microvib.plant_sim.core.plant import KINDS, Plant
    from microvib.plant_sim.rig_file import load_rig

    rig = load_rig(None)
    for kind in KINDS:
        Plant(rig, kind, max_block=2).step_block(0, np.zeros((2, 6)), np.zeros((2, 12)),
                                                 np.zeros((2, 6)))
    print("microvib-plant: kernels compiled")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    logging.basicConfig(level=args.log_level,
                        format="%(asctime)s plant %(levelname)s %(message)s")
    if args.warmup:
        return _warmup()
    from microvib.plant_sim.core.rig import RigError
    from microvib.plant_sim.rig_file import load_rig
    from microvib.plant_sim.shell.service import PlantService, PlantSettings
    from microvib.proto.settings import SettingsError, load_settings

    link = link_overrides(args)
    try:
        settings = load_settings(
            PlantSettings, args.config or os.environ.get("MICROVIB_PLANT_CONFIG"),
            "MICROVIB_PLANT_", overrides={"rig_file": args.rig_file, "model": args.model,
                                          "link": link})
        rig = load_rig(settings.rig_file or None)
    except (SettingsError, RigError) as exc:
        print(f"microvib-plant: {exc}", file=sys.stderr)
        return 2
    from microvib.plant_sim.shell.service import warm_up
    from microvib.proto import realtime as rt

    warm_up(rig, settings.model)  # at normal priority (warm_up says why)
    if rt.wanted(settings.realtime, realtime_run=False):  # before the session's threads
        logging.getLogger("microvib.plant").info("%s", rt.apply(settings.realtime, "plant")
                                                 .summary())
    service = PlantService(settings, rig)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: service.stop())
    try:
        gc.collect()
        gc.freeze()  # start-up objects never become GC work on the block path
        logging.getLogger("microvib.plant").info(
            "plant up: rig %s (%s), model %s, key microvib/%s", rig.name,
            settings.rig_file or "bundled", settings.model, settings.link.rig)
        service.run()
    finally:
        service.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
