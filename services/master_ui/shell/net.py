"""Loopback ports, router endpoints and rig keys private to one process."""

from __future__ import annotations

import os
import secrets
import socket


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def unique_rig_key(prefix: str) -> str:
    """A rig key no other lab uses: prefix, pid and random hex (a legal key chunk)."""
    return f"{prefix}-{os.getpid()}-{secrets.token_hex(4)}"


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
