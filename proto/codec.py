"""Encoding and decoding: one exception type for every way a payload can be wrong.

Receivers build one `Codec` per topic at start-up and call `decode(payload)`; anything that
is not a valid message of the topic's union in this schema version raises `ProtoError`,
which the receiver counts (per key) and logs, and then goes on.
"""

from __future__ import annotations

from typing import Any, Generic, TypeVar

import msgspec

from microvib.proto import messages as m
from microvib.proto.arrays import ProtoError

T = TypeVar("T")


class Codec(Generic[T]):
    """Encoder/decoder for one topic's message type (or closed union of types)."""

    def __init__(self, type_: Any) -> None:
        self._decoder = msgspec.msgpack.Decoder(type_)
        self._encoder = msgspec.msgpack.Encoder()

    def encode(self, msg: Any) -> bytes:
        return self._encoder.encode(msg)

    def decode(self, payload: bytes | bytearray | memoryview) -> T:
        try:
            msg = self._decoder.decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError) as exc:
            raise ProtoError(str(exc)) from None
        schema = getattr(msg, "schema", None)
        if schema != m.SCHEMA_VERSION:
            raise ProtoError(f"schema version {schema} not supported (this build speaks "
                             f"{m.SCHEMA_VERSION})")
        check_arrays(msg)
        return msg


def check_arrays(msg: Any) -> None:
    """Check that every array field's byte count matches the shape fields of its message."""
    match msg:
        case m.DriveBlock(n_ticks=b, force_n=f):
            _expect(f, b * m.N_LEGS, "force_n")
        case m.SensorBlock(n_ticks=b, n_channels=c, volts=v, force_applied_n=f):
            # accel6_true is checked by the DAQ, which keeps the block's volts without it
            _expect(v, b * c, "volts")
            if f:
                _expect(f, b * m.N_LEGS, "force_applied_n")
        case m.Accel6Block(n_ticks=b, accel=a):
            _expect(a, b * m.N_DOF, "accel")
        case m.PlantInfo(jacobian=j, model_m=mm, model_c=mc, model_k=mk):
            _expect(j, 36, "jacobian")
            for data, name in ((mm, "model_m"), (mc, "model_c"), (mk, "model_k")):
                if data:
                    _expect(data, 36, name)
        case m.SpectrumMsg(n_bins=n, amplitude=a):
            _expect(a, n * m.N_DOF, "amplitude")
        case m.StreamMsg(n=n, accel=a):
            _expect(a, n * m.N_DOF, "accel")
        case m.FrfMsg(freqs_hz=f, h_re=re, h_im=im, cond=c, coherence=coh):
            n = len(f) * 36
            _expect(re, n, "h_re")
            _expect(im, n, "h_im")
            _expect(c, len(f), "cond")
            if coh:
                _expect(coh, n, "coherence")
        case m.LoadFrf(frf=frf):
            check_arrays(frf)
        case _:
            pass


def _expect(data: bytes, n_values: int, name: str) -> None:
    if len(data) != 8 * n_values:
        raise ProtoError(f"{name}: {len(data)} bytes, expected {8 * n_values} "
                         f"({n_values} float64 values)")


_codecs: dict[Any, Codec[Any]] = {}


def codec_for(type_: Any) -> Codec[Any]:
    """The shared Codec for a type (built once)."""
    if type_ not in _codecs:
        _codecs[type_] = Codec(type_)
    return _codecs[type_]


def encode(msg: Any) -> bytes:
    """Encode any message (msgpack)."""
    return codec_for(object).encode(msg)


def decode(payload: bytes | bytearray | memoryview, type_: Any) -> Any:
    """Decode `payload` as `type_`, raising ProtoError on anything invalid."""
    return codec_for(type_).decode(payload)


def content_hash(msg: Any) -> str:
    """A message's content hash: sha256 of its msgpack encoding (fields in declaration
    order, so equal content gives an equal hash), first 16 hex digits. A plant's identity
    is the content hash of its PlantInfo (proto/README.md, "Plant identity")."""
    import hashlib

    return hashlib.sha256(encode(msg)).hexdigest()[:16]
