"""Vectorized msgpack decoding of one topic's state messages into numpy columns — checked, never assumed.

A topic's messages come from one agent with one message type, so their msgpack bytes differ only in the numbers
(seq, times, body values). For each payload length, the first payload is walked once to find where every number
sits; then the whole group, stacked as a (messages × bytes) array, must match that template byte for byte
everywhere else — every marker, key and string — and every one-byte fixint must stay a fixint. Passing that check
means each message has the template's structure, so the numbers can be read at fixed offsets with numpy. A group
that fails it (a bool that flips, a field that comes and goes, a shard's arrays) makes `columns` return None,
and the caller decodes message by message instead. Floats are read bit for bit; body integers become float64.
`valid` then applies `gridswarm.wire.decode`'s checks column-wise, so the live viewer can take a batch whole.
"""

from __future__ import annotations

from dataclasses import dataclass

import msgpack
import numpy as np

from gridswarm.coordinator.record.bulk import TopicBatch, rows_at
from gridswarm.wire import SCHEMA_VERSION, Rejected, decode, message_type

_FIXED = {0xCA: ">f4", 0xCB: ">f8", 0xCC: ">u1", 0xCD: ">u2", 0xCE: ">u4", 0xCF: ">u8",
          0xD0: ">i1", 0xD1: ">i2", 0xD2: ">i4", 0xD3: ">i8"}
_STR = {0xD9: 1, 0xDA: 2, 0xDB: 4}  # length-prefix bytes
_ARRAY = {0xDC: 2, 0xDD: 4}
_MAP = {0xDE: 2, 0xDF: 4}


RUNTIME_TYPES = ("agent.", "coord.")  # the runtime's own messages (links, status, ticks…): converted one by one
_ENVELOPE = (("v",), ("seq",), ("t_sim",), ("t_pub",))


@dataclass(frozen=True)
class Columns:
    type: str
    t_sim: np.ndarray  # float64, s
    fields: dict[str, np.ndarray]  # body field → float64, one per message
    envelope: dict[str, np.ndarray]  # v, seq, t_pub (int64; t_pub in ns)
    layouts: list[_Layout]  # one per payload length
    nested: bool  # numbers below the body's top level (arrays, maps)


@dataclass(frozen=True)
class _Number:
    path: tuple[str, ...]
    at: int  # offset of the value bytes (of the byte itself for a fixint)
    dtype: str  # ">f8" … or "pfix" / "nfix" for one-byte fixints


class _Unsupported(Exception):
    pass


def _count(b: bytes, pos: int, width: int) -> int:
    return int.from_bytes(b[pos : pos + width], "big")


def _walk(b: bytes, pos: int, path: tuple[str, ...], out: list[_Number]) -> int:
    """Record every number under ``path`` starting at ``pos``; returns the position after the object."""
    c = b[pos]
    if c <= 0x7F or c >= 0xE0:
        out.append(_Number(path, pos, "pfix" if c <= 0x7F else "nfix"))
        return pos + 1
    if c in _FIXED:
        out.append(_Number(path, pos + 1, _FIXED[c]))
        return pos + 1 + np.dtype(_FIXED[c]).itemsize
    if 0xA0 <= c <= 0xBF:
        return pos + 1 + (c & 0x1F)
    if c in _STR:
        w = _STR[c]
        return pos + 1 + w + _count(b, pos + 1, w)
    if c in (0xC0, 0xC2, 0xC3):  # nil, false, true: structure, checked as constant bytes
        return pos + 1
    if 0x80 <= c <= 0x8F or c in _MAP:
        n, pos = (c & 0x0F, pos + 1) if c <= 0x8F else (_count(b, pos + 1, _MAP[c]), pos + 1 + _MAP[c])
        for _ in range(n):
            key_start = pos
            pos = _walk(b, pos, (), [])
            key = msgpack.unpackb(b[key_start:pos])
            if not isinstance(key, str):
                raise _Unsupported("non-string map key")
            pos = _walk(b, pos, (*path, key), out)
        return pos
    if 0x90 <= c <= 0x9F or c in _ARRAY:
        n, pos = (c & 0x0F, pos + 1) if c <= 0x9F else (_count(b, pos + 1, _ARRAY[c]), pos + 1 + _ARRAY[c])
        for i in range(n):
            pos = _walk(b, pos, (*path, str(i)), out)
        return pos
    raise _Unsupported(f"msgpack type 0x{c:02x}")


def _value(mat: np.ndarray, num: _Number) -> np.ndarray | None:
    """The number at ``num`` in every row (int64 for integers, float64 for floats); None if a fixint is not."""
    column = mat[:, num.at]
    if num.dtype == "pfix":
        return column.astype(np.int64) if (column <= 0x7F).all() else None
    if num.dtype == "nfix":
        return column.astype(np.int64) - 256 if (column >= 0xE0).all() else None
    width = np.dtype(num.dtype).itemsize
    value = np.ascontiguousarray(mat[:, num.at : num.at + width]).view(num.dtype)[:, 0]
    return value.astype(np.float64 if num.dtype[1] == "f" else np.int64)


@dataclass
class _Layout:
    """Where the numbers sit in payloads of one structure, and the bytes all such payloads share."""

    type: str
    numbers: tuple[_Number, ...]
    constant: np.ndarray  # bool, per byte: not part of a number
    shared: np.ndarray  # the template's bytes at the constant positions
    template: bytes
    decodes: bool = False  # the template passed wire.decode (tried again until it does)


_LAYOUTS: dict[tuple[str, int], _Layout] = {}  # (topic, payload length) → the layout seen last
_MAX_LAYOUTS = 65_536


def _layout(template: bytes) -> _Layout | None:
    numbers: list[_Number] = []
    try:
        if _walk(template, 0, (), numbers) != len(template):
            return None
        head = msgpack.unpackb(template)
    except (_Unsupported, ValueError, msgpack.ExtraData):
        return None
    if not isinstance(head, dict) or not isinstance(head.get("type"), str) or not isinstance(head.get("body"), dict):
        return None
    if "ids" in head["body"]:
        return None  # a shard batch: its arrays fan out per agent, message by message
    constant = np.ones(len(template), bool)
    for num in numbers:
        width = 1 if num.dtype in ("pfix", "nfix") else np.dtype(num.dtype).itemsize
        constant[num.at : num.at + width] = False
    shared = np.frombuffer(template, dtype=np.uint8)[constant]
    return _Layout(head["type"], tuple(numbers), constant, shared, template)


def _group(topic: str, mat: np.ndarray) -> tuple[_Layout, dict[tuple[str, ...], np.ndarray]] | None:
    """The layout and the numbers of a (messages × length) block whose rows all have one structure; else None.

    The walk is done once per (topic, length) and kept: a later block that matches the kept template's constant
    bytes has its structure (the argument of the module docstring), so it needs no walk of its own.
    """
    key = (topic, mat.shape[1])
    kept = _LAYOUTS.get(key)
    for layout in (kept, None):
        if layout is None:
            layout = _layout(mat[0].tobytes())
            if layout is None:
                return None
        if not (mat[:, layout.constant] == layout.shared).all():
            continue
        out = {}
        for num in layout.numbers:
            value = _value(mat, num)
            if value is None:
                break  # a fixint of the other sign than the kept template's: walk this block's own
            out[num.path] = value
        else:
            if layout is not kept:
                if len(_LAYOUTS) >= _MAX_LAYOUTS:
                    _LAYOUTS.clear()
                _LAYOUTS[key] = layout
            return layout, out
    return None


def columns(batch: TopicBatch) -> Columns | None:
    """The batch as columns, or None if its messages are not uniform enough to decode this way."""
    raw = np.frombuffer(batch.data, dtype=np.uint8)
    n = len(batch)
    merged: dict[tuple[str, ...], np.ndarray] = {}
    kind: str | None = None
    layouts = []
    for length in np.unique(batch.lengths):
        rows = np.flatnonzero(batch.lengths == length)
        got = _group(batch.topic, rows_at(raw, batch.starts[rows], int(length)))
        if got is None:
            return None
        layout, values = got
        type_ = layout.type
        if kind is None:
            kind = type_
            merged = {k: np.empty(n, v.dtype) for k, v in values.items()}
        if type_ != kind or values.keys() != merged.keys():
            return None  # another type or another set of fields on the same key: not one table
        for k, v in values.items():
            if merged[k].dtype != v.dtype:  # an int here, a float there: both become float
                merged[k] = merged[k].astype(np.float64)
            merged[k][rows] = v
        layouts.append(layout)
    if kind is None or not all(k in merged for k in _ENVELOPE):
        return None
    fields = {p[1]: v.astype(np.float64) for p, v in merged.items() if len(p) == 2 and p[0] == "body"}
    nested = any(len(p) > 2 or (len(p) == 1 and p not in _ENVELOPE) for p in merged)
    return Columns(kind, merged[("t_sim",)].astype(np.float64), fields,
                   {p[0]: merged[p] for p in _ENVELOPE if p != ("t_sim",)}, layouts, nested)


def valid(cols: Columns) -> bool:
    """True if every message of the batch passes `gridswarm.wire.decode`, checked column-wise: each template
    (one per payload length) is decoded for real, and since every other row has its template's structure, only
    its numbers can differ — those get decode's checks (version, seq ≥ 0, t_pub in range, finite t_sim, each
    declared body field finite and within its bounds). Numbers deeper in the body are not checked here: False."""
    try:
        spec = message_type(cols.type)
        for layout in cols.layouts:
            if not layout.decodes:
                decode(layout.template)
                layout.decodes = True
    except (KeyError, Rejected):
        return False
    env = cols.envelope
    if cols.nested or not ((env["v"] == SCHEMA_VERSION).all() and (env["seq"] >= 0).all()
                           and (env["t_pub"] >= 0).all() and np.isfinite(cols.t_sim).all()):
        return False
    for name, values in cols.fields.items():
        f = spec.fields.get(name)
        if f is None:
            continue  # decode ignores undeclared fields
        if f.kind not in ("float", "int") or not np.isfinite(values).all():
            return False
        if (f.lo is not None and (values < f.lo).any()) or (f.hi is not None and (values > f.hi).any()):
            return False
    return True


def state_columns(batch: TopicBatch, validate: bool) -> Columns | None:
    """Columns of a batch of a family's state messages (not the runtime's own), optionally `valid`; else None."""
    if not len(batch):
        return None
    first = batch.data[int(batch.starts[0]) : int(batch.starts[0] + batch.lengths[0])]
    try:  # one message decoded to learn the type: the runtime's own (links: long arrays) skip the column walk
        head = msgpack.unpackb(first)
        if not isinstance(head, dict) or str(head.get("type", "")).startswith(RUNTIME_TYPES):
            return None
    except (ValueError, msgpack.ExtraData):
        return None
    cols = columns(batch)
    if cols is None or cols.nested or cols.type.startswith(RUNTIME_TYPES) or (validate and not valid(cols)):
        return None  # numbers below the body's top level are only converted message by message
    return cols
