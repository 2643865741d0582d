"""Settings of `microvib-ads` (TOML, then MICROVIB_ADS_<FIELD>, then the command line)."""

from __future__ import annotations

import ipaddress
from typing import Annotated

from pydantic import Field, field_validator

from microvib.ads.core.ams import AMS_TCP_PORT, PLC_PORT, net_id_bytes
from microvib.proto.settings import Frozen, LinkSettings


class AdsSettings(Frozen):
    """Where the ADS server listens, who it is, and whom it lets in.

    allowed_net_ids: the AMS Net IDs a request may come from (a TwinCAT route table);
    "*" admits any. allowed_hosts: the TCP peers (addresses or networks, CIDR) that may
    connect at all.
    """

    link: LinkSettings = LinkSettings()
    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=1, le=65535)] = AMS_TCP_PORT
    net_id: str = "127.0.0.1.1.1"
    ams_port: Annotated[int, Field(ge=1, le=65535)] = PLC_PORT
    allowed_net_ids: list[str] = Field(default_factory=lambda: ["127.0.0.1.1.1"])
    allowed_hosts: list[str] = Field(default_factory=lambda: ["127.0.0.1/32", "::1/128"])
    command_timeout_s: Annotated[float, Field(gt=0, le=120)] = 10.0
    notify_period_s: Annotated[float, Field(ge=0.001, le=1.0)] = 0.01

    @field_validator("net_id")
    @classmethod
    def _net_id(cls, v: str) -> str:
        net_id_bytes(v)
        return v

    @field_validator("allowed_net_ids")
    @classmethod
    def _net_ids(cls, v: list[str]) -> list[str]:
        for item in v:
            if item != "*":
                net_id_bytes(item)
        return v

    @field_validator("allowed_hosts")
    @classmethod
    def _hosts(cls, v: list[str]) -> list[str]:
        for item in v:
            ipaddress.ip_network(item, strict=False)
        return v


class AccessPolicy:
    """The allow-lists, checked on connect (host) and on every request (Net ID)."""

    def __init__(self, net_ids: list[str], hosts: list[str]) -> None:
        self.any_net_id = "*" in net_ids
        self.net_ids = {net_id_bytes(n) for n in net_ids if n != "*"}
        self.networks = [ipaddress.ip_network(h, strict=False) for h in hosts]

    def host_ok(self, host: str) -> bool:
        try:
            addr = ipaddress.ip_address(host.split("%", 1)[0])
        except ValueError:
            return False
        if addr.version == 6 and addr.ipv4_mapped is not None:
            addr = addr.ipv4_mapped
        return any(addr in net for net in self.networks if net.version == addr.version)

    def net_id_ok(self, net_id: bytes) -> bool:
        return self.any_net_id or net_id in self.net_ids
