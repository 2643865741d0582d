"""The embedded router: a Python process holding a router-mode Zenoh session.

It reads the same JSON5 router config as the zenohd container of docker-compose; the listen
endpoint can be overridden (`--listen tcp/127.0.0.1:PORT`, or MICROVIB_ROUTER_LISTEN). It
runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import socket
import sys
import threading
from pathlib import Path

import zenoh

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "config" / "router.json5"
log = logging.getLogger("microvib.router")


def endpoint_port(endpoint: str) -> tuple[str, int]:
    """('127.0.0.1', 7447) from 'tcp/127.0.0.1:7447'."""
    host, _, port = endpoint.partition("/")[2].rpartition(":")
    return host.strip("[]"), int(port)


def check_port_free(endpoint: str) -> None:
    """Raise OSError with a clear message when the router's TCP port is already taken."""
    host, port = endpoint_port(endpoint)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            raise OSError(f"router endpoint {endpoint}: port {port} on {host} is busy "
                          f"({exc.strerror}); choose another with --port") from None


def router_config(config_file: Path, listen: str | None) -> zenoh.Config:
    conf = zenoh.Config.from_file(str(config_file))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    return conf


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="microvib-router", description=__doc__)
    parser.add_argument("--config", type=Path,
                        default=Path(os.environ.get("MICROVIB_ROUTER_CONFIG", DEFAULT_CONFIG)))
    parser.add_argument("--listen", default=os.environ.get("MICROVIB_ROUTER_LISTEN"))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s router %(message)s")
    try:
        conf = router_config(args.config, args.listen)
        listen = json.loads(conf.get_json("listen/endpoints"))[0]
        check_port_free(listen)
    except (OSError, ValueError, zenoh.ZError) as exc:
        print(f"microvib-router: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with zenoh.open(conf) as session:
        log.info("listening on %s (zid %s)", listen, session.info.zid())
        print(f"router ready {listen}", flush=True)
        stop.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
