"""The batched form of a shard host's messages (which agents share a process: `gridswarm.plan`).

With ``launch.batch`` a shard host publishes one message per channel and step for the whole shard instead of one
per agent: the batch goes out on the key of the shard's first agent, its body holds every field as an array plus
``ids``. Receivers check that the ids are exactly the sender's shard, so a process can still speak only for its
own agents.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from gridswarm.wire import Drop, Field, MessageType, Rejected, register

BATCH_SUFFIX = ".batch"
_ARRAY_KIND = {"float": "floats", "int": "ints", "str": "strs", "floats": "floats", "ints": "ints", "strs": "strs"}


def batch_type(single: MessageType) -> MessageType:
    """The batched form of a message type (registered on first use)."""
    fields = {"ids": Field("strs", doc="agents carried, in order")}
    for name, spec in single.fields.items():
        fields[name] = Field(_ARRAY_KIND[spec.kind], lo=spec.lo, hi=spec.hi, required=spec.required, doc=spec.doc)
    return register(MessageType(single.name + BATCH_SUFFIX, fields, f"A shard's batch of {single.name}."))


def unbatch(body: dict[str, Any], fields: Sequence[str], expected_ids: Sequence[str]) -> list[tuple[str, tuple]]:
    """(agent id, values of ``fields``) per carried agent; raises `Rejected` for a malformed or foreign batch."""
    ids = body["ids"]
    if list(ids) != list(expected_ids):
        raise Rejected(Drop.SRC_MISMATCH, "batch ids are not the sender's shard")
    columns = [body[f] for f in fields]
    if any(len(c) != len(ids) for c in columns):
        raise Rejected(Drop.BODY, "batch arrays differ in length from ids")
    return [(a, tuple(float(c[i]) for c in columns)) for i, a in enumerate(ids)]


def batch_body(ids: Sequence[str], fields: dict[str, Any]) -> dict[str, Any]:
    return {"ids": list(ids), **{f: v.tolist() for f, v in fields.items()}}
