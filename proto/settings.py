"""Typed settings shared by every process: TOML file, then environment overrides.

Each service defines a frozen pydantic model with a `link: LinkSettings` field and loads it
with `load_settings(Model, path, env_prefix="MICROVIB_PLANT_")`. Precedence: model defaults <
TOML file < environment. The link settings read the common variables MICROVIB_CONNECT,
MICROVIB_RIG, MICROVIB_USER, MICROVIB_PASSWORD, MICROVIB_CREDENTIALS_FILE; service fields
read <env_prefix><FIELD>, parsed as JSON when they look like JSON (numbers, lists, true/false).
"""

from __future__ import annotations

import json
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from microvib.proto.credentials import dev_passwords, load
from microvib.proto.keys import check_rig_name

M = TypeVar("M", bound=BaseModel)

DEFAULT_ROUTER_PORT = 7447
DEFAULT_CONNECT = f"tcp/127.0.0.1:{DEFAULT_ROUTER_PORT}"
LINK_ENV = {
    "connect": "MICROVIB_CONNECT",
    "mode": "MICROVIB_LINK_MODE",
    "listen": "MICROVIB_LISTEN",
    "peer_acl": "MICROVIB_PEER_ACL",
    "rig": "MICROVIB_RIG",
    "user": "MICROVIB_USER",
    "password": "MICROVIB_PASSWORD",
    "credentials_file": "MICROVIB_CREDENTIALS_FILE",
    "production": "MICROVIB_PRODUCTION",
    "tls_root_ca": "MICROVIB_TLS_ROOT_CA",
    "tls_cert": "MICROVIB_TLS_CERT",
    "tls_key": "MICROVIB_TLS_KEY",
}


class SettingsError(ValueError):
    """Invalid configuration; the message names every bad field and what it allows."""


class Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class LinkSettings(Frozen):
    """How a process reaches the lab: the router endpoint(s), the rig key, credentials."""

    rig: str = "paper"
    connect: list[str] = Field(default_factory=lambda: [DEFAULT_CONNECT], min_length=1)
    mode: Literal["client", "peer"] = "client"
    user: str = ""
    password: str = ""
    credentials_file: str = ""
    lease_ms: Annotated[int, Field(ge=100, le=60_000)] = 1000
    open_timeout_s: Annotated[float, Field(gt=0, le=300)] = 10.0
    # Production mode (MICROVIB_PRODUCTION=1): the bundled development passwords are refused,
    # by every process and not only by the lab (in containers no lab checks them).
    production: bool = False
    # TLS links (a `tls/host:port` endpoint): the lab CA that signed the router's
    # certificate, and for mutual TLS this node's certificate and key (microvib.tls).
    tls_root_ca: str = ""
    tls_cert: str = ""
    tls_key: str = ""
    # Direct links (the block path without the router's hop): the endpoints this peer accepts
    # other block processes on, and the Zenoh config whose access_control it applies to every
    # link of its own, peers named by their certificates (`transport.peer_access_control`).
    listen: list[str] = Field(default_factory=list)
    peer_acl: str = ""

    @field_validator("rig")
    @classmethod
    def _rig(cls, v: str) -> str:
        return check_rig_name(v)

    @field_validator("connect", "listen")
    @classmethod
    def _endpoints(cls, v: list[str]) -> list[str]:
        for ep in v:
            proto, _, addr = ep.partition("/")
            if proto not in ("tcp", "udp", "tls", "quic", "unixsock-stream") or not addr:
                raise ValueError(f"endpoint {ep!r}: expected like tcp/127.0.0.1:7447")
        return v

    @model_validator(mode="after")
    def _tls(self) -> LinkSettings:
        if bool(self.tls_cert) != bool(self.tls_key):
            raise ValueError("tls_cert and tls_key: give both (mutual TLS) or neither")
        tls = [ep for ep in self.connect if ep.startswith("tls/")]
        if tls and not self.tls_root_ca:
            raise ValueError(f"tls_root_ca: needed for the TLS endpoint {tls[0]} (the lab "
                             "CA's ca.pem, MICROVIB_TLS_ROOT_CA)")
        for name in ("tls_root_ca", "tls_cert", "tls_key"):
            path = getattr(self, name)
            if path and not Path(path).is_file():
                raise ValueError(f"{name}: {path}: no such file")
        return self

    @model_validator(mode="after")
    def _direct(self) -> LinkSettings:
        if not (self.listen or self.peer_acl):
            return self
        problems = []
        if self.mode != "peer":
            problems.append("mode: direct links (listen, peer_acl) need mode 'peer'")
        if not self.peer_acl:
            problems.append("peer_acl: a peer that accepts direct links must guard them "
                            "(the router config whose access_control it applies)")
        elif not Path(self.peer_acl).is_file():
            problems.append(f"peer_acl: {self.peer_acl}: no such file")
        if not self.tls_cert:
            # Over user/password only the side that accepts a link learns who is at the other
            # end; the side that opened it could not apply its access control to it.
            problems.append("tls_cert: direct links need mutual TLS (a certificate of this "
                            "role, MICROVIB_TLS_CERT)")
        if self.credentials() is not None:
            # a peer that accepts links would have to hold the password of each peer it
            # accepts; the certificate proves who is at either end
            problems.append("user/password: direct links authenticate by certificate only "
                            "(leave MICROVIB_USER/MICROVIB_PASSWORD unset)")
        plain = [ep for ep in [*self.listen, *self.connect] if not ep.startswith("tls/")]
        if plain:
            problems.append(f"listen/connect: direct links are TLS only, got {plain[0]}")
        if problems:
            raise ValueError("; ".join(problems))
        return self

    @model_validator(mode="after")
    def _no_dev_password_in_production(self) -> LinkSettings:
        if not self.production:
            return self
        creds = self.credentials()
        if creds is not None and creds[1] in dev_passwords():
            raise ValueError(f"password: production mode refuses the bundled development "
                             f"password of {creds[0]!r}; make your own with `python -m "
                             f"microvib.credentials new FILE`")
        return self

    def credentials(self) -> tuple[str, str] | None:
        """(user, password) from the fields or from credentials_file ("user:password")."""
        if self.credentials_file:
            text = Path(self.credentials_file).read_text().strip()
            user, sep, password = text.partition(":")
            if not sep:
                raise SettingsError(f"credentials_file {self.credentials_file}: "
                                    "expected one line 'user:password'")
            return user, password
        if self.user:
            return self.user, self.password
        return None


def _env_value(raw: str) -> Any:
    try:
        return json.loads(raw)
    except ValueError:
        return raw


def _link_from_env(environ: Mapping[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for field, var in LINK_ENV.items():
        if var in environ:
            raw = environ[var]
            out[field] = [s.strip() for s in raw.split(",") if s.strip()] \
                if field in ("connect", "listen") else raw
    return out


def format_validation_error(exc: ValidationError, where: str) -> str:
    """One line per bad field: `where: field.path: message (got value)`."""
    lines = []
    for err in exc.errors():
        path = ".".join(str(p) for p in err["loc"]) or "(root)"
        got = err.get("input")
        got_s = "" if isinstance(got, dict) else f" (got {got!r})"
        lines.append(f"{where}: {path}: {err['msg']}{got_s}")
    return "\n".join(lines)


def load_settings(model: type[M], path: str | Path | None, env_prefix: str,
                  environ: Mapping[str, str] | None = None,
                  overrides: Mapping[str, Any] | None = None) -> M:
    """Build `model` from defaults < TOML file < environment < `overrides` (command line).

    `overrides` maps top-level field names to values; None values are ignored, and a
    "link" entry is merged into the link section.
    """
    environ = os.environ if environ is None else environ
    data: dict[str, Any] = {}
    if path:
        try:
            data = tomllib.loads(Path(path).read_text())
        except FileNotFoundError:
            raise SettingsError(f"{path}: no such settings file") from None
        except tomllib.TOMLDecodeError as exc:
            raise SettingsError(f"{path}: not valid TOML: {exc}") from None
    for name in model.model_fields:
        var = f"{env_prefix}{name.upper()}"
        if name != "link" and var in environ:
            data[name] = _env_value(environ[var])
    if "link" in model.model_fields:
        data["link"] = {**data.get("link", {}), **_link_from_env(environ)}
    for name, value in (overrides or {}).items():
        if value is None:
            continue
        if name == "link":
            data["link"] = {**data.get("link", {}), **value}
        else:
            data[name] = value
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise SettingsError(format_validation_error(exc, str(path or env_prefix))) from None


def link_settings(role: str, rig: str, connect: list[str],
                  creds: Mapping[str, str] | None = None, **kw: object) -> LinkSettings:
    """LinkSettings authenticated as `role` (default: the lab's credentials file)."""
    creds = load()[1] if creds is None else creds
    return LinkSettings(rig=rig, connect=connect, user=role, password=creds[role], **kw)
