"""Certificates for Zenoh TLS links between hosts: a lab CA, the router's certificate and
one client certificate per role (for mutual TLS), made with the `openssl` command line.

    python -m microvib.tls make DIR [--host NAME_OR_IP ...]

writes into DIR: ca.pem (the root every node trusts), ca.key (keep it off the lab hosts
once the certificates are made), router.pem / router.key (server certificate; its subject
alternative names are localhost, 127.0.0.1 and every --host: the names the services put in
their `tls/<host>:7447` endpoints), and <role>.pem / <role>.key for each role of
microvib.credentials.ROLES (client certificates, used when the router asks for them:
mutual TLS). Keys are EC P-256, mode 0600. Then:

- router: `microvib-router --listen tls/0.0.0.0:7447 --tls-dir DIR [--mtls]` (or the env
  MICROVIB_ROUTER_TLS_DIR / MICROVIB_ROUTER_MTLS=1; zenohd in docker-compose.tls.yml);
- each service: MICROVIB_CONNECT=tls/<router host>:7447, MICROVIB_TLS_ROOT_CA=DIR/ca.pem,
  and for mutual TLS MICROVIB_TLS_CERT=DIR/<role>.pem, MICROVIB_TLS_KEY=DIR/<role>.key;
- `microvib lab --tls-dir DIR` runs a whole lab over mutual TLS on loopback.
"""

from __future__ import annotations

import argparse
import ipaddress
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from microvib.proto.credentials import ROLES, cert_common_name

ROUTER = "router"
DAYS = 825  # the longest validity clients accept for a server certificate


class TlsError(RuntimeError):
    """Certificates could not be made (no openssl, a bad host name, ...)."""


def _openssl(*args: str) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise TlsError("openssl not found: install it (Debian: apt-get install openssl)")
    out = subprocess.run([exe, *args], capture_output=True, text=True)
    if out.returncode != 0:
        raise TlsError(f"openssl {args[0]} failed: {out.stderr.strip()}")


def _san(hosts: list[str]) -> str:
    names = []
    for h in ["localhost", "127.0.0.1", *hosts]:
        try:
            ipaddress.ip_address(h)
            names.append(f"IP:{h}")
        except ValueError:
            if not h or any(c in h for c in ",= /"):
                raise TlsError(f"host {h!r}: not a host name or IP address") from None
            names.append(f"DNS:{h}")
    return ",".join(dict.fromkeys(names))


def _issue(directory: Path, name: str, san: str, tmp: Path) -> None:
    key, csr, ext = directory / f"{name}.key", tmp / f"{name}.csr", tmp / f"{name}.ext"
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
             "-keyout", str(key), "-out", str(csr), "-subj", f"/CN={cert_common_name(name)}")
    ext.write_text(f"subjectAltName={san}\nbasicConstraints=CA:FALSE\n"
                   "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n")
    _openssl("x509", "-req", "-in", str(csr), "-CA", str(directory / "ca.pem"), "-CAkey",
             str(directory / "ca.key"), "-CAcreateserial", "-out",
             str(directory / f"{name}.pem"), "-days", str(DAYS), "-extfile", str(ext))
    os.chmod(key, 0o600)


def make(directory: str | Path, hosts: list[str] | None = None) -> Path:
    """Make the CA, the router's and every role's certificate in `directory` (module doc)."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    if (out / "ca.pem").exists():
        raise TlsError(f"{out}: certificates exist already (remove them to make new ones)")
    san = _san(list(hosts or []))
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256",
             "-nodes", "-keyout", str(out / "ca.key"), "-out", str(out / "ca.pem"), "-days",
             "3650", "-subj", "/CN=microvib lab CA", "-addext",
             "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign")
    os.chmod(out / "ca.key", 0o600)
    with tempfile.TemporaryDirectory() as tmp:
        for name in (ROUTER, *ROLES):
            _issue(out, name, san, Path(tmp))
    (out / "ca.srl").unlink(missing_ok=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m microvib.tls", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    mk = sub.add_parser("make", help="make a lab CA and the router's and roles' certificates")
    mk.add_argument("directory")
    mk.add_argument("--host", action="append", default=[],
                    help="a name or address the router is reached by (repeatable)")
    args = p.parse_args(argv)
    try:
        out = make(args.directory, args.host)
    except TlsError as exc:
        print(f"microvib.tls: {exc}", file=sys.stderr)
        return 2
    print(f"certificates in {out}: ca.pem, router.pem, " +
          ", ".join(f"{r}.pem" for r in ROLES))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
