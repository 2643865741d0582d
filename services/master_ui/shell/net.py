"""Loopback ports and rig keys private to one process."""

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
