"""Protobuf schemas generated at run time from the message types' fields, so Foxglove, Rerun's MCAP loader and the
official MCAP decoders decode every field of a recording (MCAP ``protobuf`` encoding: a FileDescriptorSet per type).

One ``.proto`` file per message type, no imports, proto3. ``kuramoto.state`` becomes ``gridswarm.kuramoto.State``:

    message State {            // the envelope (gridswarm.wire), field numbers fixed
      uint32 v = 1; string type = 2; string src = 3; uint64 seq = 4;
      double t_sim = 5;        // s of simulated time
      int64 t_pub = 6;         // wall publish time, ns since the Unix epoch
      Body body = 7;
      message Body { ... }     // the type's fields in declaration order, numbered from 1
    }

Body fields: float → double, int → int64, str → string, floats/ints/strs → repeated, map → map<string, double>,
any → bytes holding the value in msgpack, as on the wire (an untyped value may mix ns integers, which
``google.protobuf.Struct``'s doubles would round, and byte strings, which JSON cannot hold). A field that may be
absent gets proto3 ``optional`` (explicit presence); repeated and map fields always read back, empty when they
were absent: protobuf cannot tell the two apart.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import msgpack
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from gridswarm.wire import SCHEMA_VERSION, Envelope, Field, MessageType

_FD = descriptor_pb2.FieldDescriptorProto
_SCALAR = {"float": _FD.TYPE_DOUBLE, "int": _FD.TYPE_INT64, "str": _FD.TYPE_STRING, "any": _FD.TYPE_BYTES}
_REPEATED = {"floats": _FD.TYPE_DOUBLE, "ints": _FD.TYPE_INT64, "strs": _FD.TYPE_STRING}
_ENVELOPE = (("v", _FD.TYPE_UINT32), ("type", _FD.TYPE_STRING), ("src", _FD.TYPE_STRING), ("seq", _FD.TYPE_UINT64),
             ("t_sim", _FD.TYPE_DOUBLE), ("t_pub", _FD.TYPE_INT64))


def full_name(type_name: str) -> str:
    """``kuramoto.state`` → ``gridswarm.kuramoto.State`` (``tcl.state.batch`` → ``gridswarm.tcl.state.Batch``)."""
    *package, last = type_name.split(".")
    return ".".join(["gridswarm", *package, last[:1].upper() + last[1:]])


def _field(message: descriptor_pb2.DescriptorProto, name: str, number: int, type_: int,
           label: int = _FD.LABEL_OPTIONAL, type_name: str = "") -> _FD:
    f = message.field.add(name=name, number=number, type=type_, label=label, json_name=name)
    if type_name:
        f.type_name = type_name
    return f


def _body_field(body: descriptor_pb2.DescriptorProto, body_name: str, name: str, number: int, spec: Field) -> None:
    if spec.kind in _REPEATED:
        _field(body, name, number, _REPEATED[spec.kind], _FD.LABEL_REPEATED)
    elif spec.kind == "map":
        entry = body.nested_type.add(name=f"{name[:1].upper()}{name[1:]}Entry")
        entry.options.map_entry = True
        _field(entry, "key", 1, _FD.TYPE_STRING)
        _field(entry, "value", 2, _FD.TYPE_DOUBLE)
        _field(body, name, number, _FD.TYPE_MESSAGE, _FD.LABEL_REPEATED, f".{body_name}.{entry.name}")
    else:
        f = _field(body, name, number, _SCALAR[spec.kind])
        if not spec.required:  # explicit presence, as protoc writes `optional`: a synthetic oneof of its own
            f.proto3_optional = True
            f.oneof_index = len(body.oneof_decl)
            body.oneof_decl.add(name=f"_{name}")


def file_descriptor(mt: MessageType) -> descriptor_pb2.FileDescriptorProto:
    full = full_name(mt.name)
    package, _, short = full.rpartition(".")
    fd = descriptor_pb2.FileDescriptorProto(name=f"{mt.name.replace('.', '/')}.proto", package=package,
                                            syntax="proto3")
    message = fd.message_type.add(name=short)
    for number, (name, type_) in enumerate(_ENVELOPE, start=1):
        _field(message, name, number, type_)
    body = message.nested_type.add(name="Body")
    for number, (name, spec) in enumerate(mt.fields.items(), start=1):
        _body_field(body, f"{full}.Body", name, number, spec)
    _field(message, "body", len(_ENVELOPE) + 1, _FD.TYPE_MESSAGE, type_name=f".{full}.Body")
    return fd


def schema_data(mt: MessageType) -> bytes:
    """The MCAP schema of a message type: a serialized FileDescriptorSet."""
    return descriptor_pb2.FileDescriptorSet(file=[file_descriptor(mt)]).SerializeToString()


@dataclass(frozen=True)
class Codec:
    """Envelope ↔ protobuf bytes for one message type; the reading side works from the schema alone."""

    cls: type
    any_fields: frozenset[str]  # body fields carrying msgpack (``any`` fields: the schema's bytes fields)
    repeated: frozenset[str]

    def encode(self, env: Envelope) -> bytes:
        msg = self.cls(v=SCHEMA_VERSION, type=env.type, src=env.src, seq=env.seq, t_sim=env.t_sim, t_pub=env.t_pub)
        body = msg.body
        body.SetInParent()  # an empty body is still a body
        for name, value in env.body.items():
            if name in self.any_fields:
                setattr(body, name, msgpack.packb(value, use_bin_type=True))
            elif isinstance(value, Mapping):
                getattr(body, name).update(value)
            elif name in self.repeated:
                getattr(body, name).extend(value)
            else:
                setattr(body, name, value)
        return msg.SerializeToString()

    def decode(self, data: bytes) -> dict[str, Any]:
        """The envelope as a map, the way msgpack decodes it (absent optional fields left out)."""
        msg = self.cls.FromString(data)
        body: dict[str, Any] = {}
        for f in msg.body.DESCRIPTOR.fields:
            value = getattr(msg.body, f.name)
            if f.name in self.any_fields:
                if not f.has_presence or msg.body.HasField(f.name):
                    body[f.name] = msgpack.unpackb(value, raw=False)
            elif f.message_type is not None and f.message_type.GetOptions().map_entry:
                body[f.name] = dict(value)
            elif f.name in self.repeated:
                body[f.name] = list(value)
            elif not f.has_presence or msg.body.HasField(f.name):
                body[f.name] = value
        return {"v": msg.v, "type": msg.type, "src": msg.src, "seq": msg.seq, "t_sim": msg.t_sim,
                "t_pub": msg.t_pub, "body": body}


def codec_from_schema(name: str, data: bytes) -> Codec:
    """A codec for a schema as stored in a recording (``name`` is its full message name)."""
    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(data).file:
        pool.Add(fd)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
    body = cls.DESCRIPTOR.fields_by_name["body"].message_type
    any_fields = frozenset(f.name for f in body.fields if f.type == f.TYPE_BYTES)
    return Codec(cls, any_fields, frozenset(f.name for f in body.fields if f.is_repeated))


_CODECS: dict[str, Codec] = {}


def codec(mt: MessageType) -> Codec:
    """The codec of a registered message type (built once per type)."""
    found = _CODECS.get(mt.name)
    if found is None:
        found = _CODECS[mt.name] = codec_from_schema(full_name(mt.name), schema_data(mt))
    return found
