"""Bulk reading of a recording for replay and reports: payloads grouped per topic, located without a Python loop.

`gridswarm.coordinator.record.reader.iter_messages` builds an object per message, which caps a replay at about
150 k messages/s. Replaying into Rerun needs file order within a topic only, so this reader works per chunk of a
complete file: it decompresses the chunk, reads the chunk's *message index* records (per channel: log time and
offset of every message — MCAP writes them after each chunk) as numpy arrays, and reads each message's length
from its record header by fancy indexing. A group of chunks becomes one buffer; a `TopicBatch` is then just
arrays of offsets into it. Chunks outside the time window or without a wanted channel are skipped unread.
A truncated recording (no summary, no index) goes through `iter_messages`, which stops at its last whole record;
so does one stored as json or protobuf, whose messages `iter_messages` hands over re-encoded in msgpack.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import zenoh
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import get_chunk_data_stream
from mcap.summary import Summary

from gridswarm.coordinator.record.encodings import MSGPACK
from gridswarm.coordinator.record.reader import RAW, REJECTED_SUFFIX, is_complete, iter_messages

_HEAD = struct.Struct("<BQ")  # opcode u8, record length u64
_INDEX_HEAD = struct.Struct("<HI")  # message index: channel id u16, entries length u32 (bytes)
_CHUNK_HEAD = struct.Struct("<QQQI")  # chunk: message start/end time u64, uncompressed size u64, crc u32
_PAYLOAD_AT = _HEAD.size + 2 + 4 + 8 + 8  # message record: header, channel, sequence, log time, publish time


@dataclass(frozen=True)
class Window:
    """Which messages to read: keys included by a Zenoh key expression (e.g. ``gs/*/kuramoto/1/**``) and by
    none of ``exclude``, and log-time bounds in ns (inclusive start, exclusive end)."""

    keys: str | None = None
    start_ns: int | None = None
    end_ns: int | None = None
    exclude: tuple[str, ...] = ()  # key expressions whose keys are left out

    def wants_time(self, t: int) -> bool:
        return (self.start_ns is None or t >= self.start_ns) and (self.end_ns is None or t < self.end_ns)

    def wants_topic(self, topic: str) -> bool:
        """A rejected payload's topic (``<key>#rejected``) is judged by its key."""
        key = zenoh.KeyExpr(topic.removesuffix(REJECTED_SUFFIX))
        if any(zenoh.KeyExpr(x).includes(key) for x in self.exclude):
            return False
        return self.keys is None or zenoh.KeyExpr(self.keys).includes(key)


EVERYTHING = Window()


@dataclass(frozen=True)
class TopicBatch:
    """Messages of one key, in recorded order: payload i is ``data[starts[i] : starts[i] + lengths[i]]``."""

    topic: str
    data: bytes
    starts: np.ndarray  # int64
    lengths: np.ndarray  # int64
    log_ns: np.ndarray  # int64, receive time at the recorder

    def __len__(self) -> int:
        return len(self.starts)

    def payloads(self) -> list[bytes]:
        d = self.data
        return [d[s : s + n] for s, n in zip(self.starts.tolist(), self.lengths.tolist(), strict=True)]


@lru_cache(maxsize=8)
def _summary(path: str, size: int, mtime_ns: int) -> Summary | None:
    with open(path, "rb") as f:
        return make_reader(f).get_summary()


def summary(path: str | Path) -> Summary | None:
    """The summary of a complete recording (parsed once per file version), None for a truncated one."""
    if not is_complete(path):
        return None
    st = Path(path).stat()
    return _summary(str(path), st.st_size, st.st_mtime_ns)


def time_bounds(path: str | Path) -> tuple[int, int]:
    """(first, last) log time in ns of a recording's messages."""
    s = summary(path)
    if s is not None and s.statistics is not None and s.statistics.message_count:
        return s.statistics.message_start_time, s.statistics.message_end_time
    times = [m.log_time_ns for m in iter_messages(path)]
    return (min(times), max(times)) if times else (0, 0)


def channel_topics(path: str | Path, rejected: bool = False) -> list[str]:
    """Every key with valid messages in the recording, in channel order; with ``rejected``, also the
    ``<key>#rejected`` topics of payloads the recorder kept verbatim."""
    s = summary(path)
    if s is not None:
        return list(dict.fromkeys(c.topic for c in s.channels.values() if rejected or c.message_encoding != RAW))
    return list(dict.fromkeys(m.topic for m in iter_messages(path) if rejected or m.envelope is not None))


def iter_batches(path: str | Path, window: Window = EVERYTHING, group: int = 200_000) -> Iterator[list[TopicBatch]]:
    """Groups of per-topic batches of about ``group`` messages each (valid envelopes only)."""
    s = summary(path)
    if s is None or any(c.message_encoding not in (MSGPACK, RAW) for c in s.channels.values()):
        yield from _linear(path, window, group)  # truncated, or json / protobuf: through the reader, as msgpack
    else:
        yield from _chunked(path, s, window, group)


def _linear(path: str | Path, window: Window, group: int) -> Iterator[list[TopicBatch]]:
    pending: dict[str, tuple[list[bytes], list[int]]] = {}
    count = 0
    for m in iter_messages(path):
        if m.envelope is not None and window.wants_time(m.log_time_ns) and window.wants_topic(m.topic):
            payloads, logs = pending.setdefault(m.topic, ([], []))
            payloads.append(m.raw)
            logs.append(m.log_time_ns)
            count += 1
            if count >= group:
                yield [joined(t, p, n) for t, (p, n) in pending.items()]
                pending, count = {}, 0
    if pending:
        yield [joined(t, p, n) for t, (p, n) in pending.items()]


def joined(topic: str, payloads: list[bytes], logs: list[int]) -> TopicBatch:
    lengths = np.array([len(p) for p in payloads], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return TopicBatch(topic, b"".join(payloads), starts, lengths, np.array(logs, dtype=np.int64))


def _chunked(path: str | Path, s: Summary, window: Window, group: int) -> Iterator[list[TopicBatch]]:
    wanted = {cid: c.topic for cid, c in s.channels.items()
              if c.message_encoding == MSGPACK and window.wants_topic(c.topic)}
    start, end = window.start_ns, window.end_ns
    datas: list[bytes] = []
    parts: dict[int, list[tuple[np.ndarray, int]]] = {}  # channel → (message-index entries, chunk's base offset)
    base = count = 0
    with open(path, "rb") as f:
        for index in sorted(s.chunk_indexes, key=lambda c: c.chunk_start_offset):
            channels = wanted.keys() & index.message_index_offsets.keys()
            if not channels or (start is not None and index.message_end_time < start) or (
                end is not None and index.message_start_time >= end
            ):
                continue
            f.seek(index.chunk_start_offset)
            data = _chunk_records(f.read(index.chunk_length))
            f.seek(min(index.message_index_offsets.values()))
            for cid, entries in _message_index(f.read(index.message_index_length)):
                if cid in channels:
                    parts.setdefault(cid, []).append((entries, base))
                    count += len(entries)
            datas.append(data)
            base += len(data)
            if count >= group:
                yield _batches(datas, parts, wanted, window)
                datas, parts, base, count = [], {}, 0, 0
    if parts:
        yield _batches(datas, parts, wanted, window)


def _chunk_records(record: bytes) -> bytes:
    """The decompressed records of a whole chunk record (opcode and length included)."""
    pos = _HEAD.size + _CHUNK_HEAD.size
    _start, _end, size, _crc = _CHUNK_HEAD.unpack_from(record, _HEAD.size)
    (name_len,) = struct.unpack_from("<I", record, pos)
    compression = record[pos + 4 : pos + 4 + name_len].decode()
    pos += 4 + name_len
    (data_len,) = struct.unpack_from("<Q", record, pos)
    data = record[pos + 8 : pos + 8 + data_len]
    if compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "":
        return data
    chunk = Chunk.read(ReadDataStream(io.BytesIO(record[_HEAD.size :])))  # lz4, or whatever else mcap knows
    stream, length = get_chunk_data_stream(chunk)
    return stream.read(length)


def _message_index(block: bytes) -> Iterator[tuple[int, np.ndarray]]:
    """The (log time, offset) entries, as an (n, 2) u64 array, of each message index record after a chunk."""
    pos = 0
    while pos < len(block):
        _opcode, length = _HEAD.unpack_from(block, pos)
        cid, size = _INDEX_HEAD.unpack_from(block, pos + _HEAD.size)
        at = pos + _HEAD.size + _INDEX_HEAD.size
        yield cid, np.frombuffer(block, dtype="<u8", count=size // 8, offset=at).reshape(-1, 2)
        pos += _HEAD.size + length


def _batches(datas: list[bytes], parts: dict[int, list[tuple[np.ndarray, int]]], wanted: dict[int, str],
             window: Window) -> list[TopicBatch]:
    data = b"".join(datas)
    raw = np.frombuffer(data, dtype=np.uint8)
    out = []
    for cid, pieces in parts.items():
        entries = np.concatenate([e for e, _ in pieces]).astype(np.int64)
        offsets = entries[:, 1] + np.repeat([b for _, b in pieces], [len(e) for e, _ in pieces])
        order = np.argsort(offsets, kind="stable")  # file order = receive order
        offsets, log_ns = offsets[order], entries[order, 0]
        if window.start_ns is not None or window.end_ns is not None:
            keep = np.ones(len(offsets), bool)
            if window.start_ns is not None:
                keep &= log_ns >= window.start_ns
            if window.end_ns is not None:
                keep &= log_ns < window.end_ns
            offsets, log_ns = offsets[keep], log_ns[keep]
        if not len(offsets):
            continue
        record_len = rows_at(raw, offsets + 1, 8).view("<u8")[:, 0].astype(np.int64)
        out.append(TopicBatch(wanted[cid], data, offsets + _PAYLOAD_AT, record_len - (_PAYLOAD_AT - _HEAD.size),
                              log_ns))
    return out


def rows_at(raw: np.ndarray, starts: np.ndarray, width: int) -> np.ndarray:
    """The ``width`` bytes at each start, as a (len(starts), width) array: one gather over a strided view, so
    the index is one number per row, not per byte."""
    return np.lib.stride_tricks.sliding_window_view(raw, width)[starts]


def decode_all(batch: TopicBatch) -> list[dict[str, Any]]:
    """The envelopes of payloads the recorder already validated, one msgpack call each."""
    unpack = msgpack.unpackb
    return [unpack(p) for p in batch.payloads()]
