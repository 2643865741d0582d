"""Direct links: the block path without the router's hop, the access control kept.

With `microvib lab --direct` the controller, plant and DAQ are Zenoh peers linked to each
other as well as to the router. Each applies the router's own rules to its links
(`transport.peer_access_control`), with every node named by its certificate: over
user/password only the side that accepts a link learns who opened it, so the lab then
authenticates by certificate alone (router `--cert-auth`). Checked here on real sessions:
every allowed flow arrives exactly once, directly and through the router, and a node with
a valid certificate of another role (ui) that links straight to the plant and the DAQ gets
none of its blocks in."""

from __future__ import annotations

import json
import shutil
import threading
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh

from microvib import tls
from microvib.polling import wait_for
from microvib.proto.settings import LinkSettings
from microvib.proto.transport import client_config, peer_access_control
from microvib.router import DEFAULT_CONFIG, router_config
from tests.conftest import free_port

pytestmark = [pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl"),
              pytest.mark.integration]

RIG = "direct"
KEYS = {k: f"microvib/{RIG}/{k}" for k in ("plant/drive", "plant/sensors", "daq/accel6")}


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tls.make(tmp_path_factory.mktemp("tls") / "certs")


def _tls(certs: Path, role: str) -> dict[str, str]:
    return {"tls_root_ca": str(certs / "ca.pem"), "tls_cert": str(certs / f"{role}.pem"),
            "tls_key": str(certs / f"{role}.key")}


def _peer(certs: Path, role: str, connect: list[str], listen: list[str]) -> LinkSettings:
    return LinkSettings(rig=RIG, connect=connect, mode="peer", listen=listen,
                        peer_acl=str(DEFAULT_CONFIG), open_timeout_s=5.0, **_tls(certs, role))


def test_a_peer_names_every_role_by_its_certificate_and_trusts_the_router() -> None:
    router_acl = json.loads(zenoh.Config.from_file(str(DEFAULT_CONFIG))
                            .get_json("access_control"))
    acl = peer_access_control(DEFAULT_CONFIG)
    subjects = {s["id"]: s for s in acl["subjects"]}
    for s in router_acl["subjects"]:
        assert subjects[s["id"]] == {"id": s["id"], "cert_common_names": [
            f"microvib {u}" for u in s["usernames"]]}
    assert subjects["router"]["cert_common_names"] == ["microvib router"]
    assert acl["policies"][:-1] == router_acl["policies"]  # the roles' rules unchanged
    assert acl["default_permission"] == "deny"


def test_direct_link_settings_name_every_problem(tmp_path: Path) -> None:
    with pytest.raises(ValueError) as err:
        LinkSettings(connect=["tcp/127.0.0.1:7447"], listen=["tcp/127.0.0.1:7448"],
                     peer_acl=str(tmp_path / "none.json5"), user="plant", password="x")
    text = str(err.value)
    for field in ("mode", "peer_acl", "tls_cert", "user/password", "listen/connect"):
        assert field in text, field


class _Counts:
    """Samples per (node, key), and the liveliness tokens each node has seen."""

    def __init__(self) -> None:
        self.n: Counter[tuple[str, str]] = Counter()
        self.tokens: dict[str, set[str]] = {}
        self.lock = threading.Lock()

    def counter(self, node: str, key: str) -> Callable[[Any], None]:
        def on_sample(_: Any) -> None:
            with self.lock:
                self.n[node, key] += 1
        return on_sample

    def tokens_of(self, node: str) -> Callable[[Any], None]:
        def on_token(sample: Any) -> None:
            with self.lock:
                self.tokens.setdefault(node, set()).add(str(sample.key_expr))
        return on_token


def test_direct_links_carry_the_block_path_once_and_keep_the_access_control(
        certs: Path) -> None:
    r, p, d = (f"tls/127.0.0.1:{free_port()}" for _ in range(3))
    sessions: list[zenoh.Session] = []

    def open_(conf: zenoh.Config) -> zenoh.Session:
        sessions.append(zenoh.open(conf))
        return sessions[-1]

    try:
        open_(router_config(DEFAULT_CONFIG, r, tls_dir=certs, mtls=True, cert_auth=True))
        plant = open_(client_config(_peer(certs, "plant", [r], [p])))
        daq = open_(client_config(_peer(certs, "daq", [r, p], [d])))
        ctl = open_(client_config(_peer(certs, "controller", [r, p, d], [])))
        cli = open_(client_config(LinkSettings(rig=RIG, connect=[r], **_tls(certs, "cli"))))
        c = _Counts()
        subs = [plant.declare_subscriber(KEYS["plant/drive"], c.counter("plant", "drive")),
                daq.declare_subscriber(KEYS["plant/drive"], c.counter("daq", "drive")),
                daq.declare_subscriber(KEYS["plant/sensors"], c.counter("daq", "sensors")),
                ctl.declare_subscriber(KEYS["daq/accel6"], c.counter("controller", "accel6")),
                cli.declare_subscriber(KEYS["plant/drive"], c.counter("cli", "drive"))]
        for node, s in (("plant", plant), ("daq", daq)):
            subs.append(s.liveliness().declare_subscriber(f"microvib/{RIG}/alive/*",
                                                          c.tokens_of(node)))
        drive = ctl.declare_publisher(KEYS["plant/drive"])
        wait_for(lambda: drive.matching_status.matching, 10,  # type: ignore[attr-defined]
                 "the drive's subscribers")
        want = {("plant", "drive"): 50, ("daq", "drive"): 50, ("cli", "drive"): 50,
                ("daq", "sensors"): 30, ("controller", "accel6"): 20}
        wait_for(lambda: len(plant.info.peers_zid()) == 2 and len(daq.info.peers_zid()) == 2,
                 10, "the direct links")
        for _ in range(50):
            drive.put(b"d" * 1000)
        for _ in range(30):
            plant.put(KEYS["plant/sensors"], b"s" * 1000)
        for _ in range(20):
            daq.put(KEYS["daq/accel6"], b"a" * 100)
        wait_for(lambda: all(c.n[k] >= v for k, v in want.items()), 10, "every allowed block")

        # A node with the lab CA's ui certificate, linked straight to the plant and the DAQ:
        # its blocks are refused there (ui puts nothing). Its token, which ui may declare,
        # comes after them on the same links, so once both have seen it they have judged
        # every put before it.
        rogue_conf = zenoh.Config()
        for key, value in {"mode": "peer", "connect/endpoints": [p, d],
                           "listen/endpoints": [], "scouting/multicast/enabled": False,
                           "scouting/gossip/enabled": False,
                           "transport/link/tls": {
                               "root_ca_certificate": str(certs / "ca.pem"),
                               "enable_mtls": True, "verify_name_on_connect": True,
                               "connect_certificate": str(certs / "ui.pem"),
                               "connect_private_key": str(certs / "ui.key")}}.items():
            rogue_conf.insert_json5(key, json.dumps(value))
        rogue = open_(rogue_conf)
        for key in KEYS.values():
            for _ in range(10):
                rogue.put(key, b"x")
        token = rogue.liveliness().declare_token(f"microvib/{RIG}/alive/ui")
        wait_for(lambda: all(f"microvib/{RIG}/alive/ui" in c.tokens.get(n, set())
                             for n in ("plant", "daq")), 10, "the rogue's token")
        # Everything allowed arrived exactly once: never both directly and through the
        # router, and nothing of the rogue's.
        assert dict(c.n) == want
        token.undeclare()
        for sub in subs:
            sub.undeclare()
    finally:
        for s in reversed(sessions):
            s.close()


def test_the_lab_refuses_direct_links_without_certificates() -> None:
    from microvib.master_ui.shell.lab import LabOptions, command

    with pytest.raises(ValueError, match="mutual TLS"):
        LabOptions(direct=True)
    assert command("lab", ["--direct", "--pace", "fast"]) == 2


def test_the_router_authenticates_by_certificate_only_over_mutual_tls(certs: Path) -> None:
    with pytest.raises(ValueError, match="--tls-dir and --mtls"):
        router_config(DEFAULT_CONFIG, None, cert_auth=True)
    conf = router_config(DEFAULT_CONFIG, None, tls_dir=certs, mtls=True, cert_auth=True)
    assert json.loads(conf.get_json("transport/auth/usrpwd/dictionary_file")) is None
    subjects = json.loads(conf.get_json("access_control"))["subjects"]
    assert {s["id"]: s["cert_common_names"] for s in subjects}["controller"] == [
        "microvib controller"]
    assert "router" not in {s["id"] for s in subjects}  # only a peer trusts the router


def test_run_refuses_direct_links_on_a_lab_it_did_not_start() -> None:
    from microvib.master_ui.shell.run_cli import EXIT_USAGE, command

    assert command("run", ["paper-table5", "--direct", "--connect", "tcp/127.0.0.1:7447",
                           "--rig-key", "x"]) == EXIT_USAGE


def test_a_direct_lab_needs_no_credentials_file_even_in_production(certs: Path) -> None:
    """Its processes hold no password, so the bundled development file, which production
    mode refuses, is not in use."""
    from microvib.master_ui.shell.lab import Lab, LabOptions
    from microvib.proto.credentials import CredentialsError

    with pytest.raises(CredentialsError):
        Lab(LabOptions(production=True)).check_credentials()
    Lab(LabOptions(production=True, tls_dir=str(certs), direct=True)).check_credentials()
