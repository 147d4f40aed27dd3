"""Reading recordings back: messages, per-agent trajectories, run metadata and attachments.

This module owns the file layout `McapRecorder` writes (docs/architecture.md §2): one channel per key with
``message_encoding = "msgpack"`` and a ``jsonschema`` schema per message type; payloads that failed
`gridswarm.wire.decode` sit verbatim on ``<key>#rejected`` channels (no schema, ``application/octet-stream``).

A recording whose writer was killed has no footer or summary. It is read linearly instead, and the reading stops
at the last whole record: everything up to the last complete chunk is returned, a half-written tail is not.
"""

from __future__ import annotations

import io
import os
import struct
from collections import defaultdict
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, McapRecord, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC

from gridswarm.batch import BATCH_SUFFIX
from gridswarm.errors import GridswarmError, UsageError
from gridswarm.wire import Envelope

__all__ = [
    "MSGPACK",
    "RAW",
    "REJECTED_SUFFIX",
    "NotARecordingError",
    "RecordedMessage",
    "RecordingError",
    "Trajectory",
    "attachments",
    "checked_recording",
    "is_complete",
    "iter_messages",
    "metadata",
    "trajectories",
    "trajectories_of",
]

MSGPACK = "msgpack"  # message encoding of valid envelopes (MCAP registry name)
RAW = "application/octet-stream"  # message encoding of rejected payloads: opaque bytes, no schema
REJECTED_SUFFIX = "#rejected"  # '#' cannot occur in a Zenoh key expression, so topics never collide

_RECORD_HEAD = struct.Struct("<BQ")  # opcode u8, record length u64
_FOOTER_LEN = _RECORD_HEAD.size + 8 + 8 + 4


class RecordingError(GridswarmError):
    """A recording cannot be written or read as asked."""

    def __init__(self, path: str | Path, what: str) -> None:
        self.path = str(path)
        super().__init__(f"{path}: {what}")


class NotARecordingError(RecordingError, UsageError):
    """A file given to read is no recording, or one with nothing in it: the user named the wrong file."""


def checked_recording(path: Path) -> Path:
    """``path`` if it is an MCAP file holding at least one message (commands that read one refuse anything else,
    rather than report, replay or recover nothing)."""
    with open(path, "rb") as f:
        head = f.read(len(MCAP0_MAGIC))
    if not head:
        raise NotARecordingError(path, "is empty (0 bytes); expected a recording such as OUT/run.mcap")
    if head != MCAP0_MAGIC:
        raise NotARecordingError(path, "not an MCAP file")
    if next(iter_messages(path), None) is None:
        raise NotARecordingError(path, "holds no messages")
    return path


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    """One stored message; ``envelope`` is None for a payload the recorder rejected (``raw`` keeps it)."""

    topic: str
    log_time_ns: int  # receive time at the recorder, ns since the Unix epoch
    publish_time_ns: int  # sender's ``t_pub``; the log time for rejected payloads
    envelope: Envelope | None
    raw: bytes


@dataclass(frozen=True, slots=True)
class Trajectory:
    """Samples of one body field from one source, in ``seq`` order; ``value`` is (n,) or (n, k) for arrays."""

    seq: np.ndarray  # int64
    t_sim: np.ndarray  # float64, s of simulated time
    value: np.ndarray  # float64

    def __len__(self) -> int:
        return len(self.seq)


def is_complete(path: str | Path) -> bool:
    """True if the writer finished: the file ends with a footer record and the closing magic."""
    size = os.path.getsize(path)
    if size < 2 * len(MCAP0_MAGIC) + _FOOTER_LEN:
        return False
    with open(path, "rb") as f:
        f.seek(size - len(MCAP0_MAGIC) - _FOOTER_LEN)
        tail = f.read()
    opcode, length = _RECORD_HEAD.unpack_from(tail)
    return opcode == Opcode.FOOTER and length == _FOOTER_LEN - _RECORD_HEAD.size and tail.endswith(MCAP0_MAGIC)


def iter_messages(path: str | Path, *, topics: str | None = None) -> Iterator[RecordedMessage]:
    """Messages in file order (= receive order), optionally only topics matching the glob ``topics``.

    A complete file is read through its index; a truncated one linearly up to its last whole record.
    """
    if not is_complete(path):
        channels: dict[int, Channel] = {}
        for record in scan_records(path):
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise RecordingError(path, f"message on channel {record.channel_id}, which was never declared")
                if topics is None or fnmatchcase(channel.topic, topics):
                    yield _recorded(path, channel, record)
        return
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        wanted = None
        if topics is not None and summary is not None:  # let the chunk index skip chunks of other topics
            wanted = sorted({c.topic for c in summary.channels.values() if fnmatchcase(c.topic, topics)})
            if not wanted:
                return
        for _schema, channel, message in reader.iter_messages(topics=wanted, log_time_order=False):
            if topics is None or fnmatchcase(channel.topic, topics):
                yield _recorded(path, channel, message)


def trajectories(path: str | Path, msg_type: str, field: str) -> dict[str, Trajectory]:
    """``body[field]`` of every ``msg_type`` message, per source, ordered by ``seq``.

    A (src, seq) heard more than once (e.g. redelivered) is one sample: the first one recorded is kept.
    Messages without the (optional) field are skipped; if none has it, that is a mistake and raises.
    """
    return trajectories_of(path, {msg_type: (field,)})[(msg_type, field)]


def trajectories_of(
    path: str | Path, wanted: Mapping[str, Sequence[str]]
) -> dict[tuple[str, str], dict[str, Trajectory]]:
    """`trajectories` of several fields of several message types (type → fields), keyed (type, field), in one
    pass over the file. A shard's batch counts as one sample per agent it carries."""
    rows: defaultdict[tuple[str, str], defaultdict[str, list[tuple[int, float, Any]]]] = defaultdict(
        lambda: defaultdict(list))
    seen: set[str] = set()
    batched = {msg_type + BATCH_SUFFIX: msg_type for msg_type in wanted}
    for msg in iter_messages(path):
        env = msg.envelope
        if env is None:
            continue
        if env.type in batched:
            base = batched[env.type]
            for field in wanted[base]:
                for agent, value in zip(env.body.get("ids", []), env.body.get(field, ()), strict=False):
                    rows[(base, field)][agent].append((env.seq, env.t_sim, value))
        elif env.type in wanted:
            seen.add(env.type)
            for field in wanted[env.type]:
                if field in env.body:
                    rows[(env.type, field)][env.src].append((env.seq, env.t_sim, env.body[field]))
    out: dict[tuple[str, str], dict[str, Trajectory]] = {}
    for msg_type, fields in wanted.items():
        for field in fields:
            by_src = rows.get((msg_type, field), {})
            if msg_type in seen and not by_src:
                raise RecordingError(path, f"no {msg_type} message has a field {field!r}")
            out[(msg_type, field)] = {src: _trajectory(path, f"{msg_type}.{field} of {src}", samples)
                                      for src, samples in by_src.items()}
    return out


def _trajectory(path: str | Path, what: str, samples: list[tuple[int, float, Any]]) -> Trajectory:
    seq = np.array([s[0] for s in samples], dtype=np.int64)
    _, first = np.unique(seq, return_index=True)  # sorted unique seqs, index of first occurrence
    try:
        value = np.asarray([samples[i][2] for i in first], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise RecordingError(path, f"{what} is not numeric: {exc}") from None
    t_sim = np.array([samples[i][1] for i in first], dtype=np.float64)
    return Trajectory(seq=seq[first], t_sim=t_sim, value=value)


def metadata(path: str | Path) -> dict[str, dict[str, str]]:
    """Metadata records by name (a later record of the same name wins)."""
    if is_complete(path):
        with open(path, "rb") as f:
            return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    return {r.name: dict(r.metadata) for r in scan_records(path) if isinstance(r, Metadata)}


def attachments(path: str | Path) -> dict[str, bytes]:
    """Attachment contents by name (a later attachment of the same name wins)."""
    if is_complete(path):
        with open(path, "rb") as f:
            return {a.name: a.data for a in make_reader(f).iter_attachments()}
    return {r.name: r.data for r in scan_records(path) if isinstance(r, Attachment)}


def _recorded(path: str | Path, channel: Channel, message: Message) -> RecordedMessage:
    envelope = None
    if channel.message_encoding == MSGPACK:
        try:
            m = msgpack.unpackb(message.data, raw=False)
            envelope = Envelope(m["type"], m["src"], m["seq"], float(m["t_sim"]), m["t_pub"], m["body"])
        except Exception as exc:  # the recorder validated it, so this is a damaged file, not bad input
            raise RecordingError(path, f"undecodable message on {channel.topic}: {exc!r}") from exc
    return RecordedMessage(channel.topic, message.log_time, message.publish_time, envelope, bytes(message.data))


class _Prefix:
    """A read-only view of the first ``limit`` bytes of a file, so StreamReader ends on a record boundary."""

    def __init__(self, f: io.BufferedReader, limit: int) -> None:
        self._f, self.pos, self._limit = f, 0, limit

    def read(self, n: int = -1) -> bytes:
        n = self._limit - self.pos if n < 0 else min(n, self._limit - self.pos)
        data = self._f.read(n)
        self.pos += len(data)
        return data


def _whole_records_end(f: io.BufferedReader, size: int) -> int:
    """Offset just past the last record that lies wholly inside the file, found from the record framing alone."""
    pos = len(MCAP0_MAGIC)
    while pos + _RECORD_HEAD.size <= size:
        f.seek(pos)
        _opcode, length = _RECORD_HEAD.unpack(f.read(_RECORD_HEAD.size))
        if pos + _RECORD_HEAD.size + length > size:
            break
        pos += _RECORD_HEAD.size + length
    return pos


def scan_records(path: str | Path) -> Iterator[McapRecord]:
    """Every record of the whole-record prefix of a (possibly truncated) file, chunks broken up."""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        if size < len(MCAP0_MAGIC):  # killed before the magic was out
            if MCAP0_MAGIC.startswith(f.read()):
                return
            raise NotARecordingError(path, "not an MCAP file")
        end = _whole_records_end(f, size)
        f.seek(0)
        prefix = _Prefix(f, end)
        try:
            yield from StreamReader(prefix, validate_crcs=True).records  # type: ignore[arg-type]  # it only calls read()
        except EndOfFile:
            if prefix.pos != end:  # an EOF inside a record we measured as whole: damage, not truncation
                raise
