"""An in-process stand-in for `Link`: publishers that collect, subscriptions the test feeds.

`deliver(key, payload)` decodes exactly as `Link.subscribe` does (invalid payloads are
counted under the key, handler errors under key#handler), so the DAQ service runs its real
callbacks without zenoh.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import zenoh

from microvib.daq.shell.service import DaqService
from microvib.daq.shell.settings import DaqSettings
from microvib.proto import messages as m
from microvib.proto.arrays import pack
from microvib.proto.codec import Codec, ProtoError
from microvib.proto.keys import Keys
from tests.daq.helpers import MG, plant_info, triax_channels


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
            declare_subscriber=lambda key, cb, **kw: (self.presence.append(cb), _Sub())[1]))

    def publisher(self, key: str, *, express: bool = False) -> FakePublisher:
        return self.pubs.setdefault(key, FakePublisher(self._keep))

    def subscribe(self, key: str, codec: Any, handler: Any, *, in_order: bool = False
                  ) -> _Sub:
        self.handlers[key] = (codec, handler)
        return _Sub()

    def watch_presence(self, key: str, handler: Any, *, in_order: bool = False) -> _Sub:
        self.presence.append(handler)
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


# --- an in-process DAQ service on a fake link, and the controller's messages ---------------

ENC = Codec(object)


def make_service(tmp_path: Path, keep: bool = True, **kw) -> tuple[DaqService, FakeLink]:
    link = FakeLink(keep=keep)
    settings = DaqSettings(recordings_dir=str(tmp_path / "runs"), **kw)
    svc = DaqService(link, settings, plant_info(triax_channels()))  # type: ignore[arg-type]
    svc.start()
    return svc, link


def run_doc(kind: str, k: int, **kw) -> bytes:
    return ENC.encode(m.RunDoc(kind=kind, run_uid="run-0001", k=k,
                               test_name="paper-table5", **kw))


def frf_h() -> np.ndarray:
    rng = np.random.default_rng(1)
    return rng.normal(size=(4, 6, 6)) + 1j * rng.normal(size=(4, 6, 6))


def frf_msg() -> m.FrfMsg:
    h = frf_h()
    return m.FrfMsg(run_uid="id-1", method="stepped", freqs_hz=[5.0, 20.0, 150.0,
                    300.0], h_re=pack(h.real), h_im=pack(h.imag),
                    cond=pack(np.array([85.0, 30, 29.6, 29.6])))


def results_msg() -> m.ResultsMsg:
    lines = [m.LineResult(axis="x", freq_hz=20.0, target=3 * MG, actual=2.91 * MG,
                          phase_rad=0.1, error_pct=-3.0, offaxis_pct=0.0, status="pass"),
             m.LineResult(axis="rz", freq_hz=20.0, target=0.6, actual=0.5866, phase_rad=0.2,
                          error_pct=-2.23, offaxis_pct=0.0, status="pass")]
    return m.ResultsMsg(run_uid="run-0001", test_name="paper-table5", k=2000,
                        iteration=0, lines=lines)
