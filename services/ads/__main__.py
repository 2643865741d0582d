"""`microvib-ads`: the emulated PLC as an ADS device (AMS/TCP, TwinCAT 3 PLC port 851)."""

from __future__ import annotations

import argparse
import logging
import os
import sys

from microvib.proto.arguments import add_link_args, link_overrides
from microvib.proto.settings import SettingsError, load_settings


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="microvib-ads", description=__doc__)
    p.add_argument("--config", help="settings TOML (env MICROVIB_ADS_CONFIG)")
    p.add_argument("--host", help="listen address (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="AMS/TCP port (default 48898)")
    p.add_argument("--net-id", help="this device's AMS Net ID (default 127.0.0.1.1.1)")
    p.add_argument("--allow-net-id", action="append", metavar="NETID",
                   help="an AMS Net ID clients may use (repeat; default 127.0.0.1.1.1)")
    add_link_args(p)
    p.add_argument("--log-level", default="INFO")
    args = p.parse_args(argv)
    logging.basicConfig(level=args.log_level,
                        format="%(asctime)s ads %(levelname)s %(message)s")
    from microvib.ads.shell.service import serve
    from microvib.ads.shell.settings import AdsSettings

    link = link_overrides(args)
    try:
        settings = load_settings(
            AdsSettings, args.config or os.environ.get("MICROVIB_ADS_CONFIG"), "MICROVIB_ADS_",
            overrides={"host": args.host, "port": args.port, "net_id": args.net_id,
                       "allowed_net_ids": args.allow_net_id, "link": link})
    except SettingsError as exc:
        print(f"microvib-ads: {exc}", file=sys.stderr)
        return 2
    return serve(settings)


if __name__ == "__main__":
    sys.exit(main())
