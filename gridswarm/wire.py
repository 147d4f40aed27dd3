"""The wire: msgpack envelopes, their message types, and validation that counts instead of raising.

Envelope (docs/architecture.md §2): ``v`` schema version, ``type``, ``src`` agent id, ``seq``, ``t_sim`` (s of simulated
time), ``t_pub`` (wall publish time, integer ns), ``body``. A body is a map whose fields a `MessageType`
declares; the same declaration yields the JSON schema the recorder stores in MCAP.
"""

from __future__ import annotations

import functools
import math
import sys
import time
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Annotated, Any, Literal, NamedTuple, Union

import msgpack
import msgspec

SCHEMA_VERSION = 1
MAX_PAYLOAD_BYTES = 64 * 1024
_T_PUB_MAX = 2**63 - 1


class Drop(StrEnum):
    """Why an incoming message was dropped. The value is what summaries print."""

    OVERSIZE = "oversize"
    MALFORMED = "malformed"
    VERSION = "schema_version"
    ENVELOPE = "bad_envelope"
    UNKNOWN_TYPE = "unknown_type"
    BODY = "bad_body"
    NON_FINITE = "non_finite"
    RANGE = "out_of_range"
    UNKNOWN_SOURCE = "unknown_source"
    SRC_MISMATCH = "src_mismatch"
    DUPLICATE = "duplicate"
    BAD_MAC = "bad_mac"
    REPLAY = "replay"
    SEQ_JUMP = "seq_jump"  # unsigned: a seq far ahead of its sender's, which one forged message could fake
    UNKNOWN_KEY = "unknown_key"  # a key no participant of the run's plan publishes on


class Rejected(Exception):
    """Internal: raised by decoding, caught by `Inbox`; never reaches an agent's loop."""

    def __init__(self, reason: Drop, detail: str = "") -> None:
        super().__init__(f"{reason.value}: {detail}")
        self.reason = reason
        self.detail = detail


_JSON_TYPE = {"float": "number", "int": "integer", "str": "string", "map": "object"}


@dataclass(frozen=True)
class Field:
    """One body field. ``kind``: float | int | str | floats | ints | strs | map (str → finite float) | any."""

    kind: str
    lo: float | None = None
    hi: float | None = None
    required: bool = True
    doc: str = ""

    def json_schema(self) -> dict[str, Any]:
        if self.kind in ("floats", "ints", "strs"):
            item = {"floats": "number", "ints": "integer", "strs": "string"}[self.kind]
            out: dict[str, Any] = {"type": "array", "items": {"type": item}}
        elif self.kind == "any":
            out = {}
        else:
            out = {"type": _JSON_TYPE[self.kind]}
        if self.kind == "map":
            out["additionalProperties"] = {"type": "number"}
        target = out["items"] if self.kind in ("floats", "ints") else out
        if self.lo is not None and self.kind in ("float", "int", "floats", "ints"):
            target["minimum"] = self.lo
        if self.hi is not None and self.kind in ("float", "int", "floats", "ints"):
            target["maximum"] = self.hi
        if self.doc:
            out["description"] = self.doc
        return out


def _check_number(name: str, value: Any, spec: Field, integer: bool) -> None:
    if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
        raise Rejected(Drop.BODY, f"{name} must be {'an integer' if integer else 'a number'}")
    if not integer and not math.isfinite(value):
        raise Rejected(Drop.NON_FINITE, name)
    if (spec.lo is not None and value < spec.lo) or (spec.hi is not None and value > spec.hi):
        raise Rejected(Drop.RANGE, f"{name}={value!r} outside [{spec.lo}, {spec.hi}]")


def _check_field(name: str, value: Any, spec: Field) -> None:
    kind = spec.kind
    if kind == "float" or kind == "int":
        _check_number(name, value, spec, kind == "int")
    elif kind == "str":
        if not isinstance(value, str):
            raise Rejected(Drop.BODY, f"{name} must be a string")
    elif kind in ("floats", "ints"):
        if not isinstance(value, list):
            raise Rejected(Drop.BODY, f"{name} must be an array")
        for i, item in enumerate(value):
            _check_number(f"{name}[{i}]", item, spec, kind == "ints")
    elif kind == "strs":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise Rejected(Drop.BODY, f"{name} must be an array of strings")
    elif kind == "map":
        if not isinstance(value, dict):
            raise Rejected(Drop.BODY, f"{name} must be a map")
        for k, v in value.items():
            if not isinstance(k, str):
                raise Rejected(Drop.BODY, f"{name} keys must be strings")
            _check_number(f"{name}.{k}", v, spec, False)


@dataclass(frozen=True)
class MessageType:
    """A named body layout, e.g. ``kuramoto.state`` with a ``phase`` field."""

    name: str
    fields: Mapping[str, Field]
    doc: str = ""

    def check(self, body: Any) -> None:
        if type(body) is not dict:
            raise Rejected(Drop.BODY, "body must be a map")
        for name, spec in self.fields.items():
            value = body.get(name, _ABSENT)
            if value is _ABSENT:
                if spec.required:
                    raise Rejected(Drop.BODY, f"missing field {name}")
                continue
            # the hot path: a finite float inside its range; everything else takes the full check
            if spec.kind == "float" and type(value) is float and math.isfinite(value) and (
                (spec.lo is None or value >= spec.lo) and (spec.hi is None or value <= spec.hi)
            ):
                continue
            _check_field(name, value, spec)

    def json_schema(self) -> dict[str, Any]:
        envelope = {
            "v": {"type": "integer", "const": SCHEMA_VERSION},
            "type": {"type": "string", "const": self.name},
            "src": {"type": "string"},
            "seq": {"type": "integer", "minimum": 0},
            "t_sim": {"type": "number", "description": "simulated time, s"},
            "t_pub": {"type": "integer", "description": "wall publish time, ns since the Unix epoch"},
            "body": {
                "type": "object",
                "properties": {n: f.json_schema() for n, f in self.fields.items()},
                "required": [n for n, f in self.fields.items() if f.required],
            },
        }
        return {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": self.name,
            "description": self.doc,
            "type": "object",
            "properties": envelope,
            "required": list(envelope),
        }


_TYPES: dict[str, MessageType] = {}
_ABSENT = object()


def register(message_type: MessageType) -> MessageType:
    """Make a message type known to decoding (idempotent for the same declaration)."""
    existing = _TYPES.get(message_type.name)
    if existing is not None and existing != message_type:
        raise ValueError(f"message type {message_type.name!r} is already registered differently")
    if existing is None:  # a new type: the compiled decoder is built again (not for a repeat: batch_type repeats)
        _TYPES[message_type.name] = message_type
        _compiled.cache_clear()
    return message_type


def message_type(name: str) -> MessageType:
    return _TYPES[name]


class Envelope(NamedTuple):
    """A decoded, validated message (a tuple: built once per message, the cheapest record Python has)."""

    type: str
    src: str
    seq: int
    t_sim: float
    t_pub: int
    body: dict[str, Any]


def _builtin_of(obj: Any) -> Any:
    """A subclass of a builtin scalar (numpy's float64 is one of float) as that builtin, as msgpack packs it;
    anything else unsupported raises TypeError, as msgpack does."""
    for kind in (float, int, str, bytes):
        if isinstance(obj, kind):
            return kind(obj)
    raise TypeError(f"can not serialize {type(obj).__name__!r} object")


# msgspec's encoder writes the bytes msgpack's ``packb(..., use_bin_type=True)`` writes (floats as float64, ints
# in their smallest form, keys in insertion order: tests/unit/test_fuzz_wire.py holds it to that), in a third of
# the time — and every agent encodes its state every step. One encoder for every thread: msgspec (≥ 0.18.6, as pinned)
# keeps each call's state on that call's stack.
_pack = msgspec.msgpack.Encoder(enc_hook=_builtin_of).encode


def encode(type_: str, src: str, seq: int, t_sim: float, body: Mapping[str, Any], t_pub: int | None = None) -> bytes:
    return _pack(
        {
            "v": SCHEMA_VERSION,
            "type": type_,
            "src": src,
            "seq": seq,
            "t_sim": t_sim,
            "t_pub": time.time_ns() if t_pub is None else t_pub,
            "body": body,
        }
    )


def decode(payload: bytes, max_bytes: int = MAX_PAYLOAD_BYTES) -> Envelope:
    """Decode and validate one message; raises `Rejected` with the reason.

    Every message first meets the compiled decoder (`_compiled`), which takes exactly the envelopes genuine
    senders write; whatever it refuses — bad, or merely unusual (an extra field, a type with optional fields) —
    goes through `checked_decode`, the reference, which accepts it or names what is wrong."""
    if len(payload) > max_bytes:
        raise Rejected(Drop.OVERSIZE, f"{len(payload)} bytes > {max_bytes}")
    env = compiled_decode(payload)
    return env if env is not None else checked_decode(payload, max_bytes)


def compiled_decode(payload: bytes) -> Envelope | None:
    """The compiled decoder alone: the envelope, or None where it refuses (then `checked_decode` decides)."""
    decoder, names = _compiled()
    try:
        env = decoder.decode(payload)
    except REFUSED:
        return None
    return Envelope(names[type(env)], env.src, env.seq, env.t_sim, env.t_pub, _asdict(env.body))


def checked_decode(payload: bytes, max_bytes: int = MAX_PAYLOAD_BYTES) -> Envelope:
    """`decode` in plain Python, check by check: the reference the compiled decoder must agree with."""
    if len(payload) > max_bytes:
        raise Rejected(Drop.OVERSIZE, f"{len(payload)} bytes > {max_bytes}")
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types for garbage
        raise Rejected(Drop.MALFORMED, type(exc).__name__) from None
    if type(msg) is not dict:
        raise Rejected(Drop.MALFORMED, "not a map")
    v = msg.get("v")
    if v != SCHEMA_VERSION or type(v) is not int:
        raise Rejected(Drop.VERSION, repr(v))
    try:
        type_, src, seq, t_sim, t_pub, body = (
            msg["type"], msg["src"], msg["seq"], msg["t_sim"], msg["t_pub"], msg["body"]
        )
    except KeyError as exc:
        raise Rejected(Drop.ENVELOPE, f"missing {exc.args[0]}") from None
    # `type(x) is int` also refuses bools (a subclass of int), and is the cheapest check there is
    if type(type_) is not str or type(src) is not str:
        raise Rejected(Drop.ENVELOPE, "type and src must be strings")
    if type(seq) is not int or seq < 0:
        raise Rejected(Drop.ENVELOPE, "seq must be a non-negative integer")
    if type(t_pub) is not int or not 0 <= t_pub <= _T_PUB_MAX:
        raise Rejected(Drop.ENVELOPE, "t_pub must be integer ns")
    if type(t_sim) is not float and type(t_sim) is not int:
        raise Rejected(Drop.ENVELOPE, "t_sim must be a number")
    if not math.isfinite(t_sim):
        raise Rejected(Drop.NON_FINITE, "t_sim")
    spec = _TYPES.get(type_)
    if spec is None:
        raise Rejected(Drop.UNKNOWN_TYPE, type_)
    spec.check(body)
    return Envelope(type_, src, seq, float(t_sim), t_pub, body)


_FLOAT_MAX = sys.float_info.max
_asdict = msgspec.structs.asdict


def _integer(lo: float | None, hi: float | None) -> Any:
    """An int field (no bool: msgspec refuses it, as `_check_number` does) inside [lo, hi]."""
    bounds = {**({"ge": math.ceil(lo)} if lo is not None else {}), **({"le": math.floor(hi)} if hi is not None else {})}
    return Annotated[int, msgspec.Meta(**bounds)] if bounds else int


def _number(lo: float | None, hi: float | None) -> Any:
    """A float-or-int field (`_check_number`'s rule: no bool, no NaN or ±inf, inside [lo, hi]); ints stay ints,
    as the reference leaves them."""
    finite = msgspec.Meta(ge=-_FLOAT_MAX if lo is None else max(lo, -_FLOAT_MAX),  # finite bounds refuse NaN, ±inf
                          le=_FLOAT_MAX if hi is None else min(hi, _FLOAT_MAX))
    return Union[Annotated[float, finite], _integer(lo, hi)]  # noqa: UP007 (built at run time)


def _field_type(spec: Field) -> Any:
    return {
        "float": lambda: _number(spec.lo, spec.hi), "int": lambda: _integer(spec.lo, spec.hi), "str": lambda: str,
        "floats": lambda: list[_number(spec.lo, spec.hi)], "ints": lambda: list[_integer(spec.lo, spec.hi)],
        "strs": lambda: list[str], "map": lambda: dict[str, _number(spec.lo, spec.hi)],
    }[spec.kind]()


def _compilable(spec: MessageType) -> bool:
    """Whether the compiled decoder can take this type exactly: every field required (its body holds just what
    came) and none of kind ``any`` (free content, which only the reference inspects)."""
    return all(f.required and f.kind != "any" for f in spec.fields.values())


@functools.cache
def _envelope_struct(name: str) -> type[msgspec.Struct]:
    """The msgspec struct of one compilable type's envelope, tagged by its ``type``; built once per type (a type is
    never registered differently, so it cannot go stale)."""
    spec = _TYPES[name]
    body = msgspec.defstruct(f"{spec.name}/body", [(n, _field_type(f)) for n, f in spec.fields.items()],
                             forbid_unknown_fields=True)
    return _envelope_of(name, body)


def _envelope_of(name: str, body: type[msgspec.Struct]) -> type[msgspec.Struct]:
    return msgspec.defstruct(
        f"{name}/envelope",
        [("v", Literal[SCHEMA_VERSION]), ("src", str), ("seq", _integer(0, None)),
         ("t_sim", Annotated[float, msgspec.Meta(ge=-_FLOAT_MAX, le=_FLOAT_MAX)]),
         ("t_pub", _integer(0, _T_PUB_MAX)), ("body", body)],
        tag_field="type", tag=name, forbid_unknown_fields=True)


@functools.cache
def _compiled() -> tuple[msgspec.msgpack.Decoder, dict[type, str]]:
    """One msgspec decoder for every compilable registered type, tagged by the envelope's ``type``; rebuilt when a
    type is registered. Unknown fields are refused, so what it accepts the reference accepts as well, with the
    same values (tests/unit/test_fuzz_wire.py holds it to that)."""
    structs = {_envelope_struct(spec.name): spec.name for spec in _TYPES.values() if _compilable(spec)}
    if not structs:  # nothing registered yet: a decoder that refuses everything sends all to the reference
        structs[msgspec.defstruct("none/envelope", [], tag_field="type", tag="")] = ""
    return msgspec.msgpack.Decoder(Union[tuple(structs)]), structs  # noqa: UP007


def typed_decoder(type_name: str) -> msgspec.msgpack.Decoder | None:
    """The compiled decoder of one registered type alone, for a receiver that expects just that type (a neighbour
    table): its ``decode`` gives the envelope as a struct — ``src``, ``seq``, ``t_sim``, ``t_pub``, and the body's
    fields as attributes of ``body`` — with no `Envelope` or body dict built. It accepts what `compiled_decode`
    accepts of that type, and raises ``msgspec.DecodeError`` / ``ValidationError`` on anything else (then
    `decode` decides). None for a type the compiled decoders cannot take exactly."""
    spec = _TYPES.get(type_name)
    if spec is None or not _compilable(spec):
        return None
    return msgspec.msgpack.Decoder(_envelope_struct(type_name))


def narrowed_decoder(type_name: str, narrowed: Mapping[str, Any]) -> msgspec.msgpack.Decoder:
    """`typed_decoder` for a type with optional fields or fields of kind ``any``, each ``any`` narrowed to the
    msgspec type in ``narrowed`` — what its genuine sender writes there (the tick's state board:
    `gridswarm.state_board.tick_decoder`). An optional field that did not come is ``msgspec.UNSET``. It accepts a
    subset of what `decode` accepts, with the same values, and raises ``msgspec.DecodeError`` /
    ``ValidationError`` on the rest (then `decode` decides)."""
    spec = _TYPES[type_name]
    untyped = sorted(n for n, f in spec.fields.items() if f.kind == "any" and n not in narrowed)
    if untyped or set(narrowed) - set(spec.fields):
        raise ValueError(f"{type_name}: narrow exactly its fields of kind any ({untyped or sorted(narrowed)})")
    fields = [(n, narrowed.get(n) or _field_type(f)) if f.required else
              (n, narrowed.get(n) or _field_type(f), msgspec.UNSET) for n, f in spec.fields.items()]
    body = msgspec.defstruct(f"{spec.name}/narrowed body", fields, forbid_unknown_fields=True, kw_only=True)
    return msgspec.msgpack.Decoder(_envelope_of(spec.name, body))


REFUSED = (msgspec.DecodeError, msgspec.ValidationError)  # what a compiled decoder raises where it refuses


@dataclass
class DropCounter:
    """Dropped messages per source and reason; each (source, reason) is logged once."""

    by_source: defaultdict[str, Counter[str]] = field(default_factory=lambda: defaultdict(Counter))
    log: Any = None  # a callable(str) or None
    _logged: set[tuple[str, str]] = field(default_factory=set)

    def count(self, source: str, reason: Drop, detail: str = "") -> None:
        self.by_source[source][reason.value] += 1
        if self.log is not None and (source, reason.value) not in self._logged:
            self._logged.add((source, reason.value))
            self.log(f"dropping messages from {source}: {reason.value} ({detail}); further ones counted silently")

    def by_reason(self) -> dict[str, int]:
        total: Counter[str] = Counter()
        for counts in self.by_source.values():
            total.update(counts)
        return dict(total)

    def total(self) -> int:
        return sum(self.by_reason().values())


def source_of(payload: bytes) -> str:
    """Best-effort ``src`` of a payload that failed validation, for counting."""
    try:
        msg = msgpack.unpackb(payload, raw=False)
        src = msg.get("src") if isinstance(msg, dict) else None
        return src if isinstance(src, str) and len(src) < 64 else "?"
    except Exception:
        return "?"


def register_all(types: Iterable[MessageType]) -> None:
    for t in types:
        register(t)
