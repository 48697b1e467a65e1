"""The wire contract, in one place: keys (``keys``), the envelope (``envelope``), binary
messages (``proto``) and JSON messages (``models``). ``schema_for`` gives what the MCAP
recorder registers, so the wire and the recording use the same schemas.
"""

from __future__ import annotations

from services.wire import models, proto
from services.wire.envelope import Envelope, EnvelopeError
from services.wire.keys import STREAMS, WIRE_VERSION, ParsedKey, UnknownKey, key, parse

__all__ = ["Envelope", "EnvelopeError", "STREAMS", "WIRE_VERSION", "ParsedKey", "UnknownKey", "key", "parse",
           "schema_for", "models", "proto"]

_ENCODINGS = {"json": ("jsonschema", "json"), "protobuf": ("protobuf", "protobuf")}


def schema_for(stream: str) -> tuple[str, str, bytes, str]:
    """(schema name, MCAP schema encoding, schema data, MCAP message encoding) of a stream."""
    s = STREAMS[stream]
    schema_encoding, message_encoding = _ENCODINGS[s.encoding]
    if s.encoding == "protobuf":
        return s.schema, schema_encoding, proto.SCHEMAS[s.schema], message_encoding
    if s.schema not in models.MODELS:
        raise UnknownKey(f"stream {stream}: schema {s.schema} is not defined yet")
    return s.schema, schema_encoding, models.json_schema(s.schema), message_encoding
