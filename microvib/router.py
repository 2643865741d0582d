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
from microvib.proto.transport import ROUTER_CONFIG, by_certificate, router_config_file

DEFAULT_CONFIG = ROUTER_CONFIG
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


def tls_config(tls_dir: str | Path, mtls: bool) -> dict[str, object]:
    """transport/link/tls of a router serving TLS with the certificates of microvib.tls in
    tls_dir; mtls: clients must show a certificate signed by the lab CA."""
    d = Path(tls_dir).resolve()
    files = {"root_ca_certificate": d / "ca.pem", "listen_certificate": d / "router.pem",
             "listen_private_key": d / "router.key"}
    missing = [str(p) for p in files.values() if not p.is_file()]
    if missing:
        raise ValueError(f"TLS: missing {', '.join(missing)} (make them with "
                         "`python -m microvib.tls make DIR`)")
    return {**{k: str(v) for k, v in files.items()}, "enable_mtls": mtls}


def router_config(config_file: Path, listen: str | None,
                  dictionary: str | Path | None = None, production: bool = False,
                  tls_dir: str | Path | None = None, mtls: bool = False,
                  cert_auth: bool = False) -> zenoh.Config:
    """The router's config; raises CredentialsError for a bad or (production) dev dictionary.

    cert_auth: every node authenticates by its certificate alone (mutual TLS), no
    user/password; the access rules name the roles by their certificates' CN. Direct links
    need it (`microvib lab --direct`)."""
    conf = zenoh.Config.from_file(str(config_file))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    if tls_dir:
        conf.insert_json5("transport/link/tls", json.dumps(tls_config(tls_dir, mtls)))
    if cert_auth:
        if not (tls_dir and mtls):
            raise ValueError("certificate authentication needs --tls-dir and --mtls")
        conf.insert_json5("transport/auth/usrpwd", json.dumps({}))
        acl = json.loads(conf.get_json("access_control"))
        conf.insert_json5("access_control", json.dumps(by_certificate(acl)))
        return conf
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
                        default=router_config_file())
    parser.add_argument("--listen", default=os.environ.get("MICROVIB_ROUTER_LISTEN"))
    parser.add_argument("--credentials", metavar="FILE",
                        default=os.environ.get("MICROVIB_ROUTER_CREDENTIALS"),
                        help="user/password dictionary (default: the config's)")
    parser.add_argument("--tls-dir", default=os.environ.get("MICROVIB_ROUTER_TLS_DIR"),
                        help="serve TLS with the certificates of `python -m microvib.tls "
                             "make DIR` (listen on tls/...)")
    parser.add_argument("--mtls", action="store_true",
                        default=os.environ.get("MICROVIB_ROUTER_MTLS", "") in ("1", "true"),
                        help="with --tls-dir: clients must show a certificate of the lab CA")
    parser.add_argument("--cert-auth", action="store_true",
                        default=os.environ.get("MICROVIB_ROUTER_CERT_AUTH", "") in ("1", "true"),
                        help="with --tls-dir --mtls: authenticate by certificate only, no "
                             "user/password (what direct links need)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s router %(message)s")
    try:
        conf = router_config(args.config, args.listen, args.credentials,
                             cr.production_requested(), args.tls_dir, args.mtls,
                             args.cert_auth)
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
    mtls = json.loads(conf.get_json("transport/link/tls/enable_mtls"))
    auth = (f"user/password from {dictionary}" if dictionary
            else "certificates (mutual TLS)" if mtls else "NO authentication")
    if not acl.get("enabled"):
        return f"{auth}, NO access control"
    return (f"{auth}, access control on (default {acl.get('default_permission')}, "
            f"{len(acl.get('rules') or [])} rules, {len(acl.get('subjects') or [])} subjects)")


if __name__ == "__main__":
    sys.exit(main())
