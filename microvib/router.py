"""The embedded router: a Python process holding a router-mode Zenoh session.

It reads the same JSON5 router config as the zenohd container of docker-compose; the listen
endpoint can be overridden (`--listen tcp/127.0.0.1:PORT`, or MICROVIB_ROUTER_LISTEN), and so
can the user/password dictionary (`--credentials FILE`, or MICROVIB_ROUTER_CREDENTIALS; by
default the config's `dictionary_file`, relative to the config file's directory). The
dictionary's `router` line, when present, is the router's own user and password. With
MICROVIB_PRODUCTION=1 it refuses to start on the bundled development credentials. It runs
until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
from pathlib import Path

import zenoh

from microvib.master_ui.shell.net import check_port_free
from microvib.proto import credentials as cr
from microvib.proto import realtime as rt

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "config" / "router.json5"
log = logging.getLogger("microvib.router")


def dictionary_path(conf: zenoh.Config, config_file: Path, override: str | Path | None
                    ) -> Path | None:
    """The user/password dictionary: the override, else the config's (relative to its file)."""
    if override:
        return Path(override).resolve()
    configured = json.loads(conf.get_json("transport/auth/usrpwd/dictionary_file"))
    if not configured:
        return None
    return (config_file.resolve().parent / configured).resolve()


def router_config(config_file: Path, listen: str | None,
                  dictionary: str | Path | None = None, production: bool = False
                  ) -> zenoh.Config:
    """The router's config; raises CredentialsError for a bad or (production) dev dictionary."""
    conf = zenoh.Config.from_file(str(config_file))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    path = dictionary_path(conf, config_file, dictionary)
    if path is not None:
        users = cr.read_file(path)  # zenoh's own error for a bad file is far less clear
        if production:
            cr.check_production(path, users)
        usrpwd = {"dictionary_file": str(path)}
        if cr.ROUTER_USER in users:
            usrpwd |= {"user": cr.ROUTER_USER, "password": users[cr.ROUTER_USER]}
        conf.insert_json5("transport/auth/usrpwd", json.dumps(usrpwd))
    elif production:
        raise cr.CredentialsError("production mode needs authentication "
                                  "(no user/password dictionary configured)")
    return conf


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="microvib-router", description=__doc__)
    parser.add_argument("--config", type=Path,
                        default=Path(os.environ.get("MICROVIB_ROUTER_CONFIG", DEFAULT_CONFIG)))
    parser.add_argument("--listen", default=os.environ.get("MICROVIB_ROUTER_LISTEN"))
    parser.add_argument("--credentials", metavar="FILE",
                        default=os.environ.get("MICROVIB_ROUTER_CREDENTIALS"),
                        help="user/password dictionary (default: the config's)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s router %(message)s")
    try:
        conf = router_config(args.config, args.listen, args.credentials,
                             cr.production_requested())
        listen = json.loads(conf.get_json("listen/endpoints"))[0]
        check_port_free(listen)
    except (OSError, ValueError, zenoh.ZError) as exc:
        print(f"microvib-router: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if rt.wanted(rt.RealtimeSettings(), realtime_run=False):  # before zenoh's threads start
        log.info("%s", rt.apply(rt.RealtimeSettings(), "router").summary())
    with zenoh.open(conf) as session:
        log.info("listening on %s (zid %s); %s", listen, session.info.zid(), _security(conf))
        print(f"router ready {listen}", flush=True)
        # Started by the lab: also end when the lab is gone, should its parent-death signal
        # ever miss (the router is the one child every other process depends on).
        parent = os.getppid() if os.environ.get("MICROVIB_EXIT_WITH_PARENT") else None
        while not stop.wait(0.2):
            if parent is not None and os.getppid() != parent:
                log.warning("the lab (pid %d) is gone: stopping", parent)
                break
    return 0


def _security(conf: zenoh.Config) -> str:
    acl = json.loads(conf.get_json("access_control"))
    dictionary = json.loads(conf.get_json("transport/auth/usrpwd/dictionary_file"))
    auth = f"user/password from {dictionary}" if dictionary else "NO authentication"
    if not acl.get("enabled"):
        return f"{auth}, NO access control"
    return (f"{auth}, access control on (default {acl.get('default_permission')}, "
            f"{len(acl.get('rules') or [])} rules, {len(acl.get('subjects') or [])} subjects)")


if __name__ == "__main__":
    sys.exit(main())
