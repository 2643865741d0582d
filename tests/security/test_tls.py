"""Issue 14, finding 7: Zenoh links over (mutual) TLS.

Before, traffic between hosts was plain TCP and no certificate identified a node. Now a lab
made with `python -m microvib.tls make DIR` runs over mutual TLS on loopback: the pipeline
(a 10 s jog: every drive, sensor and accel6 block, contiguous) passes, and a node without
a valid certificate (none, a self-signed one, plain TCP, an untrusted CA) cannot connect."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
import zenoh

from microvib import tls
from microvib.proto.settings import LinkSettings
from microvib.proto.transport import base_config, client_config
from tests.foundation.test_pipeline import _contiguous, run_jog

# a TLS router and nodes: Zenoh sessions
pytestmark = [pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl"),
              pytest.mark.integration]


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tls.make(tmp_path_factory.mktemp("tls") / "certs")


def _rogue(tmp: Path) -> tuple[Path, Path]:
    """A self-signed certificate for 127.0.0.1: valid in form, signed by no lab CA."""
    key, pem = tmp / "rogue.key", tmp / "rogue.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt",
                    "ec_paramgen_curve:P-256", "-nodes", "-keyout", str(key), "-out", str(pem),
                    "-days", "30", "-subj", "/CN=rogue", "-addext",
                    "subjectAltName=IP:127.0.0.1"], check=True, capture_output=True)
    return key, pem


def _router(certs: Path, port: int) -> zenoh.Session:
    conf = base_config("router")
    conf.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    from microvib.router import tls_config

    conf.insert_json5("transport/link/tls", json.dumps(tls_config(certs, mtls=True)))
    return zenoh.open(conf)


def _connects(link: LinkSettings) -> bool:
    try:
        session = zenoh.open(client_config(link))
    except zenoh.ZError:
        return False
    session.close()
    return True


def test_certificates_are_made_for_the_router_and_every_role(certs: Path):
    names = {p.name for p in certs.iterdir()}
    assert {"ca.pem", "router.pem", "router.key", "controller.pem", "plant.key"} <= names
    assert (certs / "plant.key").stat().st_mode & 0o077 == 0
    with pytest.raises(tls.TlsError, match="exist already"):
        tls.make(certs)


def test_a_node_without_a_valid_certificate_cannot_connect(certs: Path, tmp_path: Path):
    from tests.conftest import free_port

    port = free_port()
    router = _router(certs, port)
    try:
        ep = [f"tls/127.0.0.1:{port}"]
        quick = {"rig": "tlstest", "open_timeout_s": 2.0}
        ok = LinkSettings(connect=ep, tls_root_ca=str(certs / "ca.pem"),
                          tls_cert=str(certs / "daq.pem"), tls_key=str(certs / "daq.key"),
                          **quick)
        assert _connects(ok)
        no_cert = LinkSettings(connect=ep, tls_root_ca=str(certs / "ca.pem"), **quick)
        assert not _connects(no_cert)
        key, pem = _rogue(tmp_path)
        rogue = LinkSettings(connect=ep, tls_root_ca=str(certs / "ca.pem"), tls_cert=str(pem),
                             tls_key=str(key), **quick)
        assert not _connects(rogue)
        # a node that trusts another CA does not take the router for the lab's
        untrusting = LinkSettings(connect=ep, tls_root_ca=str(pem),
                                  tls_cert=str(certs / "daq.pem"),
                                  tls_key=str(certs / "daq.key"), **quick)
        assert not _connects(untrusting)
        plain = LinkSettings(connect=[f"tcp/127.0.0.1:{port}"], **quick)
        assert not _connects(plain)
    finally:
        router.close()


def test_tls_settings_are_checked():
    with pytest.raises(ValueError, match="tls_root_ca"):
        LinkSettings(connect=["tls/127.0.0.1:7447"])
    with pytest.raises(ValueError, match="tls_cert and tls_key"):
        LinkSettings(tls_cert="/x.pem")


@pytest.mark.integration
def test_a_lab_over_mutual_tls_passes_the_pipeline_test_with_and_without_direct_links(
        certs: Path, tmp_path: Path):
    """Through the router, and with the block processes linked directly (`--direct`,
    tests/security/test_direct.py): every block once, in order, and the same accel6."""
    digests = []
    for name, direct in (("tls", False), ("tlsdirect", True)):
        obs, digest = run_jog(tmp_path, name, tls_dir=str(certs), direct=direct)
        for topic in ("drive", "sensors", "accel6"):
            assert obs.blocks[topic] and _contiguous(obs.blocks[topic]), (name, topic)
        assert obs.ticks("drive") == obs.ticks("sensors") == obs.ticks("accel6"), name
        digests.append(digest)
    assert digests[0] == digests[1]


def test_the_compose_tls_override_is_complete_and_its_router_keys_are_zenohs(
        certs: Path) -> None:
    """docker-compose.tls.yml, without a Docker engine: every service of docker-compose.yml
    connects over TLS with its own role's certificate (files microvib.tls makes), and the
    router's --cfg keys, with the certificate paths mapped to this host, make a zenoh router
    that admits a client of the lab CA and refuses one without a certificate."""
    import yaml

    from tests.conftest import REPO, free_port

    base = yaml.safe_load((REPO / "docker-compose.yml").read_text())["services"]
    tls_over = yaml.safe_load((REPO / "docker-compose.tls.yml").read_text())["services"]
    for name in base:
        if name == "router":
            continue
        env = tls_over[name]["environment"]
        role = base[name]["environment"]["MICROVIB_USER"]
        assert env["MICROVIB_CONNECT"] == "tls/router:7447", name
        assert env["MICROVIB_TLS_CERT"] == f"/certs/{role}.pem", name
        for var in ("MICROVIB_TLS_ROOT_CA", "MICROVIB_TLS_CERT", "MICROVIB_TLS_KEY"):
            assert (certs / Path(env[var]).name).is_file(), (name, var)
        # the base file's other volumes are kept (compose replaces a service's list)
        assert set(base[name].get("volumes", [])) <= set(tls_over[name]["volumes"]), name
    args = tls_over["router"]["command"]
    conf = base_config("router")
    port = free_port()
    conf.insert_json5("listen/endpoints", json.dumps([f"tls/127.0.0.1:{port}"]))
    for i, a in enumerate(args):
        if a == "--cfg" and "/tls/" in args[i + 1]:
            key, _, value = args[i + 1].partition(":")
            conf.insert_json5(key, value.replace("/certs", str(certs)))
    router = zenoh.open(conf)
    try:
        ep, ca = [f"tls/127.0.0.1:{port}"], str(certs / "ca.pem")
        assert _connects(LinkSettings(connect=ep, tls_root_ca=ca, open_timeout_s=2.0,
                                      tls_cert=str(certs / "ui.pem"),
                                      tls_key=str(certs / "ui.key")))
        assert not _connects(LinkSettings(connect=ep, tls_root_ca=ca, open_timeout_s=2.0))
    finally:
        router.close()
