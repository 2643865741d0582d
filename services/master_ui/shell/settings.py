"""Settings of the UI process (TOML keys = field names; env MICROVIB_UI_<FIELD>)."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from microvib.proto.settings import Frozen, LinkSettings


class UiSettings(Frozen):
    """host/port: where the web app listens (loopback by default). status_hz / live_hz:
    frame rates to each browser (bounded). max_points: points per axis in a live plot.
    recordings_dir: where the DAQ writes runs (for the history's downloads).
    allowed_hosts: the host names this UI answers to (the Host header's name, without the
    port; loopback by default); add the name or address a desk PC uses to reach it.
    max_body_bytes: the largest request body accepted (test specs are a few kB).
    profiles_dir: where saved test profiles go ("" = `profiles` inside recordings_dir)."""

    link: LinkSettings = LinkSettings()
    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=0, le=65535)] = 8080
    status_hz: Annotated[float, Field(gt=0, le=20)] = 4.0
    live_hz: Annotated[float, Field(gt=0, le=30)] = 5.0
    max_points: Annotated[int, Field(ge=50, le=5000)] = 800
    queue_size: Annotated[int, Field(ge=1, le=64)] = 4
    recordings_dir: str = "runs"
    profiles_dir: str = ""
    log_level: str = "INFO"
    allowed_hosts: Annotated[list[str], Field(min_length=1)] = Field(
        default_factory=lambda: ["127.0.0.1", "localhost", "::1"])
    max_body_bytes: Annotated[int, Field(ge=1024, le=64 * 1024 * 1024)] = 1024 * 1024

    def profiles_path(self) -> str:
        return self.profiles_dir or f"{self.recordings_dir.rstrip('/')}/profiles"
