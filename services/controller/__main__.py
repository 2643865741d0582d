"""`microvib-controller`: the emulated Beckhoff PLC process."""

from __future__ import annotations

import argparse
import logging
import sys

from microvib.proto.arguments import add_link_args, link_overrides
from microvib.proto.settings import SettingsError, load_settings


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="microvib-controller", description=__doc__)
    parser.add_argument("--config", help="settings TOML (env MICROVIB_CONTROLLER_CONFIG)")
    parser.add_argument("--pace", choices=["fast", "realtime", "step"])
    parser.add_argument("--block-ticks", type=int)
    add_link_args(parser)
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level, format="%(asctime)s controller %(levelname)s "
                        "%(message)s")
    from microvib.controller.shell.service import ControllerSettings, serve

    link = link_overrides(args)
    import os
    try:
        settings = load_settings(
            ControllerSettings, args.config or os.environ.get("MICROVIB_CONTROLLER_CONFIG"),
            "MICROVIB_CONTROLLER_",
            overrides={"pace": args.pace, "block_ticks": args.block_ticks, "link": link})
    except SettingsError as exc:
        print(f"microvib-controller: {exc}", file=sys.stderr)
        return 2
    return serve(settings)


if __name__ == "__main__":
    sys.exit(main())
