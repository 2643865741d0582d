"""The lab's credentials: one Zenoh user per role, their passwords in a credentials file
(part of the contract: every service authenticates as its role).

A credentials file has one `user:password` line per role (controller, plant, daq, ui, cli,
lab, ads) and one for the router itself; it is also the router's user/password dictionary, so it
has no comments and no blank lines (zenohd refuses them). The username is the role name: the
access-control list in `config/router.json5` matches it.

Where the lab finds it: `microvib lab --credentials FILE`, else MICROVIB_LAB_CREDENTIALS,
else the bundled development file `config/credentials.dev`. Production mode (`microvib lab
--production` or MICROVIB_PRODUCTION=1) refuses the bundled file and any of its passwords.

`python -m microvib.credentials new FILE` writes a file of fresh random passwords (mode 0600)
and prints the matching variables for docker-compose.
"""

from __future__ import annotations

import argparse
import os
import secrets
import sys
from collections.abc import Mapping
from pathlib import Path

ROLES = ("controller", "plant", "daq", "ui", "cli", "lab", "ads")
SERVICE_ROLES = ("controller", "plant", "daq", "ui", "ads")  # compose's services
ROUTER_USER = "router"


def cert_common_name(name: str) -> str:
    """The subject CN of a role's (or the router's) certificate made by microvib.tls; direct
    links identify their peers by it."""
    return f"microvib {name}"
CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"
DEV_FILE = CONFIG_DIR / "credentials.dev"
FILE_ENV = "MICROVIB_LAB_CREDENTIALS"
PRODUCTION_ENV = "MICROVIB_PRODUCTION"


class CredentialsError(ValueError):
    """A credentials file is missing, malformed, incomplete, or not allowed here."""


def read_file(path: str | Path) -> dict[str, str]:
    """user -> password from a `user:password` per line file, checked as zenohd checks it."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise CredentialsError(f"credentials file {path}: {exc.strerror}") from None
    out: dict[str, str] = {}
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()  # the final newline
    for n, line in enumerate(lines, 1):
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            raise CredentialsError(f"credentials file {path}, line {n}: expected "
                                   "'user:password' (no comments, no blank lines)")
        if user in out:
            raise CredentialsError(f"credentials file {path}, line {n}: user {user!r} twice")
        out[user] = password
    return out


def resolve_file(explicit: str | Path | None = None,
                 environ: Mapping[str, str] | None = None) -> Path:
    """The credentials file: explicit, else $MICROVIB_LAB_CREDENTIALS, else the dev file."""
    environ = os.environ if environ is None else environ
    return Path(explicit or environ.get(FILE_ENV) or DEV_FILE).resolve()


def load(explicit: str | Path | None = None,
         environ: Mapping[str, str] | None = None) -> tuple[Path, dict[str, str]]:
    """(path, user -> password) with every role present."""
    path = resolve_file(explicit, environ)
    creds = read_file(path)
    missing = [r for r in ROLES if r not in creds]
    if missing:
        raise CredentialsError(f"credentials file {path}: no line for role(s) "
                               f"{', '.join(missing)} (one 'role:password' line per role)")
    return path, creds


def dev_passwords() -> set[str]:
    return set(read_file(DEV_FILE).values())


def production_requested(flag: bool = False, environ: Mapping[str, str] | None = None) -> bool:
    """The flag, or MICROVIB_PRODUCTION read as the services read it (pydantic's bool: 1, y,
    yes, on, t, true / 0, n, no, off, f, false), so that the lab, the router and every
    service agree on one value; anything else is an error, as it is for the services."""
    environ = os.environ if environ is None else environ
    raw = environ.get(PRODUCTION_ENV, "").strip()
    if flag or not raw:
        return flag
    from pydantic import TypeAdapter, ValidationError

    try:
        return TypeAdapter(bool).validate_python(raw)
    except ValidationError:
        raise CredentialsError(f"{PRODUCTION_ENV}={raw!r}: expected a boolean (1/0, yes/no, "
                               "y/n, true/false, on/off)") from None


def check_production(path: Path, creds: Mapping[str, str]) -> None:
    """Raise CredentialsError when the bundled development credentials are in use."""
    dev = dev_passwords()
    weak = sorted(user for user, pw in creds.items() if pw in dev)
    if path.resolve() == DEV_FILE.resolve() or weak:
        which = f" (development passwords for: {', '.join(weak)})" if weak else ""
        raise CredentialsError(
            f"production mode refuses the bundled development credentials: "
            f"{path}{which}. Make your own with `python -m microvib.credentials new FILE` "
            f"and pass it with --credentials FILE or {FILE_ENV}=FILE.")


def role_env(role: str, creds: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment that gives a service process its role's credentials."""
    creds = load()[1] if creds is None else creds
    return {"MICROVIB_USER": role, "MICROVIB_PASSWORD": creds[role]}


def new_file(path: Path) -> dict[str, str]:
    """Write fresh random passwords for every role and the router (mode 0600)."""
    creds = {user: secrets.token_urlsafe(24) for user in (*ROLES, ROUTER_USER)}
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write("".join(f"{u}:{p}\n" for u, p in creds.items()))
    return creds


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m microvib.credentials",
                                description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    new = sub.add_parser("new", help="write a credentials file of fresh random passwords")
    new.add_argument("file", type=Path)
    chk = sub.add_parser("check", help="check a credentials file (and for production use)")
    chk.add_argument("file", type=Path, nargs="?")
    chk.add_argument("--production", action="store_true")
    args = p.parse_args(argv)
    try:
        if args.cmd == "new":
            creds = new_file(args.file)
            print(f"# wrote {args.file} (mode 0600); for docker-compose (.env):")
            print(f"{FILE_ENV}={args.file.resolve()}")
            for role in SERVICE_ROLES:
                print(f"MICROVIB_PASSWORD_{role.upper()}={creds[role]}")
            return 0
        path, creds = load(args.file)
        if production_requested(args.production):
            check_production(path, creds)
        print(f"{path}: ok ({len(creds)} users)")
        return 0
    except FileExistsError:
        print(f"{p.prog}: {args.file} exists; not overwritten", file=sys.stderr)
    except CredentialsError as exc:
        print(f"{p.prog}: {exc}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
