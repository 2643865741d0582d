"""`microvib-ui`: the master computer's web interface (Starlette on uvicorn, loopback)."""

from __future__ import annotations

import argparse
import logging
import os
import socket
import sys

from microvib.proto.arguments import add_link_args, link_overrides
from microvib.proto.settings import SettingsError, load_settings


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="microvib-ui", description=__doc__)
    parser.add_argument("--port", type=int, help="HTTP port (default 8080)")
    parser.add_argument("--host", help="listen address (default 127.0.0.1)")
    parser.add_argument("--config", help="settings TOML (env MICROVIB_UI_CONFIG)")
    add_link_args(parser)
    args = parser.parse_args(argv)
    from microvib.master_ui.shell.settings import UiSettings

    link = link_overrides(args)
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
    # Bind the HTTP port before the liveliness token goes up: once the lab sees 'ui', a
    # browser's connection is accepted (it waits in the backlog until the app runs).
    try:
        sock = listen_socket(settings.host, settings.port)
    except OSError as exc:
        print(f"microvib-ui: cannot listen on {settings.host}:{settings.port}: {exc}",
              file=sys.stderr)
        return 2
    from microvib.proto.transport import Link

    link = Link(settings.link, "ui")  # presence early: the lab waits for this token
    from microvib.master_ui.shell.web import serve

    return serve(settings, link, sock)


def listen_socket(host: str, port: int) -> socket.socket:
    """A listening TCP socket for uvicorn (port 0: any free port)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, port))
    sock.listen(128)
    sock.set_inheritable(True)
    return sock


if __name__ == "__main__":
    sys.exit(main())
