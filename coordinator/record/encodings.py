"""How a recording stores its messages: ``msgpack`` as the bus carried them (the default), or ``json`` /
``protobuf`` for tools that cannot decode msgpack (Foxglove, Rerun's MCAP loader, generic MCAP readers).

Names are MCAP's well-known encodings. msgpack and json channels carry the message type's jsonschema; protobuf
channels a FileDescriptorSet generated from the type's fields (`protobuf_schema`). Every encoding reads back into
the same envelope map, so reports and replays treat all three alike.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import msgpack

from gridswarm.coordinator.record import protobuf_schema
from gridswarm.errors import GridswarmError
from gridswarm.wire import SCHEMA_VERSION, Envelope, MessageType, message_type

MSGPACK, JSON, PROTOBUF = "msgpack", "json", "protobuf"
NAMES = (MSGPACK, JSON, PROTOBUF)


@dataclass(frozen=True)
class Encoding:
    """One way of storing envelopes: the MCAP message and schema encodings, the schema of a type, the bytes."""

    name: str
    schema_encoding: str
    schema_name: Callable[[MessageType], str]
    schema_data: Callable[[MessageType], bytes]
    encode: Callable[[Envelope, bytes], bytes]  # (validated envelope, its msgpack payload) → stored bytes


def _jsonschema(mt: MessageType) -> bytes:
    return json.dumps(mt.json_schema()).encode()


def _base64(value: object) -> dict[str, str]:
    """JSON has no byte strings (an ``any`` field may hold some, e.g. the lockstep board): ``{"base64": …}``."""
    if isinstance(value, bytes):
        return {"base64": base64.b64encode(value).decode()}
    raise TypeError(f"{type(value).__name__} is not JSON")


def _json(env: Envelope, payload: bytes) -> bytes:
    return json.dumps({"v": SCHEMA_VERSION, "type": env.type, "src": env.src, "seq": env.seq, "t_sim": env.t_sim,
                       "t_pub": env.t_pub, "body": env.body}, separators=(",", ":"), default=_base64).encode()


def _protobuf(env: Envelope, payload: bytes) -> bytes:
    return protobuf_schema.codec(message_type(env.type)).encode(env)


ENCODINGS = {
    MSGPACK: Encoding(MSGPACK, "jsonschema", lambda mt: mt.name, _jsonschema, lambda env, payload: payload),
    JSON: Encoding(JSON, "jsonschema", lambda mt: mt.name, _jsonschema, _json),
    PROTOBUF: Encoding(PROTOBUF, "protobuf", lambda mt: protobuf_schema.full_name(mt.name),
                       protobuf_schema.schema_data, _protobuf),
}


def encoding(name: str) -> Encoding:
    try:
        return ENCODINGS[name]
    except KeyError:
        raise GridswarmError(f"unknown recording encoding {name!r}; choose one of {', '.join(NAMES)}") from None


# -- the reading side ---------------------------------------------------------------------------------------------
@lru_cache(maxsize=256)
def _protobuf_reader(schema_name: str, schema_data: bytes) -> Callable[[bytes], dict[str, Any]]:
    return protobuf_schema.codec_from_schema(schema_name, schema_data).decode


def reader(message_encoding: str, schema_name: str, schema_data: bytes) -> Callable[[bytes], dict[str, Any]]:
    """Stored bytes → the envelope as a map (what msgpack would decode), for one channel's encoding and schema."""
    if message_encoding == MSGPACK:
        return lambda data: msgpack.unpackb(data, raw=False)
    if message_encoding == JSON:
        return json.loads
    if message_encoding == PROTOBUF:
        return _protobuf_reader(schema_name, schema_data)
    raise GridswarmError(f"no reader for message encoding {message_encoding!r}")
