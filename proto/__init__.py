"""microvib wire contract: messages, key expressions, codec and session settings.

This package is the only thing the four services share. A hardware driver that replaces
`plant_sim` implements what `proto/README.md` describes and nothing else.
"""

from microvib.proto.codec import ProtoError, decode, encode
from microvib.proto.messages import SCHEMA_VERSION

__all__ = ["SCHEMA_VERSION", "ProtoError", "decode", "encode"]
