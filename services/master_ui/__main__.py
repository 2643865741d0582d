"""`microvib-ui`: the master computer's web interface (Starlette on uvicorn, loopback)."""

from __future__ import annotations

import argparse
import logging
import os
import sys

from microvib.proto.settings import SettingsError, load_settings


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="microvib-ui", description=__doc__)
    parser.add_argument("--port", type=int, help="HTTP port (default 8080)")
    parser.add_argument("--host", help="listen address (default 127.0.0.1)")
    parser.add_argument("--config", help="settings TOML (env MICROVIB_UI_CONFIG)")
    parser.add_argument("--rig", help="rig key name (the <rig> in microvib/<rig>/...)")
    parser.add_argument("--connect", help="router endpoint(s), comma separated")
    args = parser.parse_args(argv)
    from microvib.master_ui.shell.settings import UiSettings

    link = {k: v for k, v in {"rig": args.rig,
                              "connect": args.connect.split(",") if args.connect else None
                              }.items() if v is not None}
    rec = os.environ.get("MICROVIB_DAQ_RECORDINGS_DIR")  # the lab sets it for the DAQ
    try:
        settings = load_settings(
            UiSettings, args.config or os.environ.get("MICROVIB_UI_CONFIG"), "MICROVIB_UI_",
            overrides={"port": args.port, "host": args.host, "link": link,
                       "recordings_dir": rec if rec and
                       "MICROVIB_UI_RECORDINGS_DIR" not in os.environ else None})
    except SettingsError as exc:
        print(f"microvib-ui: {exc}", file=sys.stderr)
        return 2
    logging.basicConfig(level=settings.log_level,
                        format="%(asctime)s ui %(levelname)s %(message)s")
    from microvib.proto.transport import Link

    link = Link(settings.link, "ui")  # presence first: the lab waits for this token
    from microvib.master_ui.shell.web import serve

    return serve(settings, link)


if __name__ == "__main__":
    sys.exit(main())
