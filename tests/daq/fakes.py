"""An in-process stand-in for `Link`: publishers that collect, subscriptions the test feeds.

`deliver(key, payload)` decodes exactly as `Link.subscribe` does (invalid payloads are
counted under the key, handler errors under key#handler), so the DAQ service runs its real
callbacks without zenoh.
"""

from __future__ import annotations

from collections import Counter
from types import SimpleNamespace
from typing import Any

import zenoh
from microvib.proto.codec import ProtoError
from microvib.proto.keys import Keys


class FakePublisher:
    def __init__(self, keep: bool) -> None:
        self.keep = keep
        self.payloads: list[bytes] = []
        self.count = 0
        self.last: bytes = b""

    def put(self, payload: bytes) -> None:
        self.count += 1
        self.last = bytes(payload)
        if self.keep:
            self.payloads.append(self.last)


class _Sub:
    def undeclare(self) -> None:
        pass


class FakeLink:
    def __init__(self, rig: str = "fake", keep: bool = True) -> None:
        self.keys = Keys(rig)
        self.decode_errors: Counter[str] = Counter()
        self.pubs: dict[str, FakePublisher] = {}
        self.handlers: dict[str, tuple[Any, Any]] = {}
        self.presence: list[Any] = []
        self._keep = keep
        self.session = SimpleNamespace(liveliness=lambda: SimpleNamespace(
            declare_subscriber=lambda key, cb: (self.presence.append(cb), _Sub())[1]))

    def publisher(self, key: str, *, express: bool = False) -> FakePublisher:
        return self.pubs.setdefault(key, FakePublisher(self._keep))

    def subscribe(self, key: str, codec: Any, handler: Any) -> _Sub:
        self.handlers[key] = (codec, handler)
        return _Sub()

    def count_error(self, key: str, exc: Exception) -> None:
        self.decode_errors[key] += 1

    def deliver(self, key: str, payload: bytes) -> None:
        """Decode for the subscription matching `key` (wildcards as zenoh matches them)."""
        (sub_key,) = [k for k in self.handlers
                      if zenoh.KeyExpr(k).intersects(zenoh.KeyExpr(key))]
        codec, handler = self.handlers[sub_key]
        key = sub_key
        try:
            msg = codec.decode(payload)
        except ProtoError as exc:
            self.count_error(key, exc)
            return
        try:
            handler(msg)
        except Exception:
            self.decode_errors[f"{key}#handler"] += 1
            raise
