"""The MCAP recorder: every message heard on the bus, as received, in one indexed file (docs/architecture.md §2).

It mirrors mcap's writer lifecycle — start, add, finish — as a context manager. The layout it writes is the one
`gridswarm.coordinator.record.reader` reads: one channel per key, msgpack messages, a jsonschema schema per message
type, zstd chunks; rejected payloads are kept verbatim on ``<key>#rejected`` — one channel per reason, named in
its metadata (``reason``): those that fail `gridswarm.wire.decode` in `add`, and whatever its caller rejects
(`reject`: the recorder admits like a receiver, `gridswarm.coordinator.record.admission`).

Durability: a chunk is written and handed to the OS once it reaches ``chunk_bytes`` or once ``flush_s`` has passed
since the previous one, so a kill -9 loses at most about ``flush_s`` of messages and the rest stays readable.

Threads and signals: `add` may be called from subscriber threads while the main thread calls `finish`; a lock
serialises them. A SIGTERM/SIGINT handler should best set a flag and let the main flow call `finish`. If it calls
`finish` itself while this thread is inside `add`, the finish is deferred to the end of that `add`. If it raises,
the exception may land inside mcap's writer and leave it half-updated; the recorder then writes nothing more and
`finish` only closes the file, which then reads like a killed one (state "broken": all but the open chunk).

A disk that refuses a write (full, over quota, an I/O error) raises `RecorderWriteError`, which says what the file
keeps (its complete chunks, readable with `gridswarm recover`) and how many received messages are lost; the
recorder then writes nothing more and `finish` only closes the file.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import threading
import time
from collections import Counter
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import IO, Any

from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from gridswarm.coordinator.disk import disk_of
from gridswarm.coordinator.record.reader import MSGPACK, RAW, REJECTED_SUFFIX, RecordingError
from gridswarm.wire import Envelope, Rejected, decode, message_type

__all__ = ["McapRecorder", "RecorderWriteError"]

_UINT32 = 0xFFFFFFFF
_UINT64 = 2**64 - 1

try:
    _LIBRARY = f"gridswarm {version('gridswarm')}"
except PackageNotFoundError:  # running from a source tree that was never installed
    _LIBRARY = "gridswarm unknown"


class RecorderWriteError(RecordingError):
    """The recording's file system refused a write (ENOSPC, EDQUOT, EIO …); the file keeps its complete chunks."""

    def __init__(self, path: str | Path, exc: OSError, kept_bytes: int, kept_messages: int, lost_messages: int) -> None:
        self.errno_name = errno.errorcode.get(exc.errno or 0, "EIO")
        self.kept_bytes = kept_bytes  # bytes the file system took
        self.kept_messages = kept_messages  # messages in the file's complete chunks
        self.lost_messages = lost_messages  # received, but in no complete chunk
        super().__init__(
            path, f"cannot write ({self.errno_name}: {exc.strerror or exc}) on {disk_of(path)}; the file keeps "
            f"{kept_messages} messages in the complete chunks of its {kept_bytes} bytes (`gridswarm recover` reads "
            f"them); {lost_messages} received messages are lost")


class McapRecorder:
    """Writes one recording. Use as ``with McapRecorder(path, metadata=...) as rec: rec.add(key, payload, t)``."""

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_bytes: int = 256 * 1024,
        flush_s: float = 0.5,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        attachments: list[tuple[str, str, bytes]] | None = None,
    ) -> None:
        if chunk_bytes <= 0:
            raise RecordingError(path, f"chunk_bytes must be positive, got {chunk_bytes}")
        if not flush_s >= 0:
            raise RecordingError(path, f"flush_s must be >= 0 s, got {flush_s}")
        self.path = Path(path)
        self._chunk_bytes = chunk_bytes
        self._flush_s = flush_s  # s of wall time
        self._pending_metadata = [(name, _check_metadata(path, name, data)) for name, data in (metadata or {}).items()]
        self._attachments = list(attachments or [])
        self._state = "new"  # new → open → finished | broken (closed without a footer)
        self._lock = threading.RLock()  # reentrant so a signal handler on a thread inside add() cannot deadlock
        self._busy = False
        self._finish_deferred = False
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._schemas: dict[str, int] = {}  # message type → schema id
        self._channels: dict[tuple[str, str], int] = {}  # (key, message type or REJECTED_SUFFIX + reason) → id
        self._per_key: Counter[str] = Counter()
        self._rejected: Counter[str] = Counter()
        self._bytes = 0
        self._dropped = 0  # add() after finish, or after the writer broke
        self._chunk_end = 0  # file offset after the last chunk written
        self._chunk_time = 0.0  # monotonic s of the last chunk written
        self._added = 0  # messages handed to the writer
        self._kept = 0  # of them, in chunks the OS has
        self.failure: RecorderWriteError | None = None  # the write error that stopped the recording

    # lifecycle ------------------------------------------------------------------------------------------------
    def __enter__(self) -> McapRecorder:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.finish()

    def start(self) -> McapRecorder:
        """Create the file and write the header, run metadata and attachments."""
        with self._lock:
            if self._state != "new":
                raise RecordingError(self.path, f"start() on a recorder that is already {self._state}")
            self._file = open(self.path, "wb")  # noqa: SIM115  (owned by the recorder, closed in finish())
            try:
                self._writer = Writer(self._file, chunk_size=self._chunk_bytes, compression=CompressionType.ZSTD)
                self._writer.start(profile="", library=_LIBRARY)
                now = time.time_ns()
                for name, data in self._pending_metadata:
                    self._writer.add_metadata(name, data)
                for name, media_type, data in self._attachments:  # create_time 0 = unknown, per the MCAP spec
                    self._writer.add_attachment(0, now, name, media_type, data)
                self._file.flush()  # the header must be on disk before any chunk can be useful
            except OSError as exc:
                self._state = "broken"
                raise self._write_failed(exc) from None
            except BaseException:
                self._state = "broken"
                self._file.close()
                raise
            self._pending_metadata.clear()
            self._state = "open"
            self._chunk_end, self._chunk_time = self._file.tell(), time.monotonic()
        return self

    def finish(self) -> None:
        """Write the last chunk, the summary and the footer, and close the file. Idempotent."""
        with self._lock:
            if self._busy:  # re-entered from a signal handler on this thread, mid-add: finish when add is done
                self._finish_deferred = True
                return
            self._finish()

    def _finish(self) -> None:
        if self._state not in ("new", "open"):
            return
        if self._file is None:  # never started
            self._state = "finished"
            return
        writer, self._writer, self._state = self._writer, None, "broken"
        try:  # footer and summary only if the writer is sound; else the file ends at its last whole record
            if writer is not None:
                writer.finish()
                self._file.flush()
                self._chunk_end, self._kept = self._file.tell(), self._added
                self._state = "finished"
        except OSError as exc:
            raise self._write_failed(exc) from None
        finally:
            self._close_file()

    # writing ----------------------------------------------------------------------------------------------------
    def add(self, key: str, payload: bytes, log_time_ns: int) -> bool:
        """Store one payload heard on ``key`` at ``log_time_ns`` (receive time, ns since the Unix epoch).

        Returns True if it was a valid envelope; an invalid one is stored on ``key#rejected`` and counted by
        reason. After `finish` (messages still arriving during shutdown) it is dropped and counted.
        """
        payload = bytes(payload)
        self._check_add(log_time_ns)
        try:
            env = decode(payload)
        except Rejected as exc:
            self.reject(key, payload, log_time_ns, exc.reason.value)
            return False
        return self.add_envelope(key, payload, env, log_time_ns)

    def add_envelope(self, key: str, payload: bytes, env: Envelope, log_time_ns: int) -> bool:
        """Store a payload already decoded (and admitted) as ``env``; False if it was dropped after `finish`."""
        self._check_add(log_time_ns)
        with self._writing() as writer:
            if writer is None:
                self._dropped += 1
                return False
            self._added += 1
            channel = self._channel(writer, key, env.type)
            writer.add_message(channel, log_time=log_time_ns, data=payload, publish_time=env.t_pub,
                               sequence=env.seq & _UINT32)
            self._per_key[key] += 1
            self._bytes += len(payload)
            self._after_add(writer)
            return True

    def reject(self, key: str, payload: bytes, log_time_ns: int, reason: str) -> None:
        """Keep a rejected payload verbatim on ``key#rejected``, on that key's channel for ``reason``."""
        self._check_add(log_time_ns)
        with self._writing() as writer:
            if writer is None:
                self._dropped += 1
                return
            self._added += 1
            self._rejected[reason] += 1
            channel = self._channel(writer, key, None, reason)
            writer.add_message(channel, log_time=log_time_ns, data=payload, publish_time=log_time_ns)
            self._bytes += len(payload)
            self._after_add(writer)

    def _check_add(self, log_time_ns: int) -> None:
        if isinstance(log_time_ns, bool) or not isinstance(log_time_ns, int) or not 0 <= log_time_ns <= _UINT64:
            raise RecordingError(self.path, f"log_time_ns must be integer ns since the epoch, got {log_time_ns!r}")
        if self._state == "new":
            raise RecordingError(self.path, "add() before start(): use the recorder as a context manager")

    def flush(self) -> None:
        """Write the chunk in progress now and hand everything to the OS."""
        with self._writing() as writer:
            if writer is not None:
                self._flush_chunk(writer)

    def flush_if_due(self) -> bool:
        """Flush if ``flush_s`` has passed since the last chunk; True if it did.

        `add` only looks at the clock when a message arrives, so an idle loop should call this: otherwise a quiet
        spell would keep the open chunk in memory, where a kill would lose it.
        """
        with self._writing() as writer:
            if writer is None or time.monotonic() - self._chunk_time < self._flush_s:
                return False
            self._flush_chunk(writer)
            return True

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add a metadata record (e.g. the closing summary of a run); before `start` it joins the initial ones."""
        data = _check_metadata(self.path, name, data)
        with self._writing() as writer:
            if self._state == "new":
                self._pending_metadata.append((name, data))
            elif writer is None:
                raise RecordingError(self.path, f"add_metadata({name!r}) on a {self._public_state()} recorder")
            else:
                writer.add_metadata(name, data)
                self._flush_chunk(writer)  # a closing summary is worth a chunk boundary: make it durable now

    def stats(self) -> dict[str, Any]:
        """Valid messages per key and in total, rejected by reason, dropped, payload and file bytes, and the state."""
        with self._lock:
            return {
                "messages": dict(self._per_key),
                "total": sum(self._per_key.values()),
                "rejected": dict(self._rejected),
                "dropped": self._dropped,
                "state": self._public_state(),
                "bytes": self._bytes,
                "file_bytes": self._file.tell() if self._state == "open" and self._file else self._chunk_end,
            }

    # internals --------------------------------------------------------------------------------------------------
    def _public_state(self) -> str:
        return "broken" if self._state == "open" and self._writer is None else self._state

    @contextmanager
    def _writing(self) -> Iterator[Writer | None]:
        """Hold the lock around a write; yields None once finished. Runs a finish deferred by a signal handler."""
        with self._lock:
            self._busy = True
            writer = self._writer if self._state == "open" else None
            try:
                yield writer
            except OSError as exc:  # the disk refused: what the file keeps is what the OS has
                self._writer = None
                raise self._write_failed(exc) from None
            except BaseException:
                if writer is not None:  # an exception (or a raising signal handler) inside the writer: stop using it
                    self._writer = None
                raise
            finally:
                self._busy = False
                if self._finish_deferred:
                    self._finish()

    def _channel(self, writer: Writer, key: str, type_name: str | None, reason: str = "") -> int:
        """Channel for (key, type) — or, with no type, for the key's payloads rejected for ``reason`` —
        registering the type's schema once. Several types on one key → several channels."""
        slot = (key, type_name or REJECTED_SUFFIX + reason)
        channel = self._channels.get(slot)
        if channel is not None:
            return channel
        if type_name is None:
            channel = writer.register_channel(key + REJECTED_SUFFIX, RAW, 0,
                                              {"gridswarm": "rejected", "reason": reason})
        else:
            schema = self._schemas.get(type_name)
            if schema is None:
                data = json.dumps(message_type(type_name).json_schema()).encode()
                schema = self._schemas[type_name] = writer.register_schema(type_name, "jsonschema", data)
            channel = writer.register_channel(key, MSGPACK, schema, {})
        self._channels[slot] = channel
        return channel

    def _after_add(self, writer: Writer) -> None:
        """Make a chunk the writer just cut (size limit) reach the OS; cut one if flush_s has passed."""
        assert self._file is not None
        if self._file.tell() != self._chunk_end:
            self._file.flush()
            self._chunk_end, self._chunk_time, self._kept = self._file.tell(), time.monotonic(), self._added
        elif time.monotonic() - self._chunk_time >= self._flush_s:
            self._flush_chunk(writer)

    def _flush_chunk(self, writer: Writer) -> None:
        assert self._file is not None
        writer.flush()
        self._chunk_end, self._chunk_time, self._kept = self._file.tell(), time.monotonic(), self._added

    def _write_failed(self, exc: OSError) -> RecorderWriteError:
        """Close the file and remember the first write error with what the file keeps."""
        self._close_file(quiet=True)
        if self.failure is None:
            size = self.path.stat().st_size
            kept = self._kept + self._tail_messages(size)
            self.failure = RecorderWriteError(self.path, exc, size, kept, self._added - kept)
        return self.failure

    def _tail_messages(self, size: int) -> int:
        """Messages in whole chunks after the last chunk known to be out: the writer may have cut one more that the
        OS took before it refused the rest (a chunk is whole iff it reads back with a valid CRC)."""
        n = 0
        with open(self.path, "rb") as f:
            f.seek(self._chunk_end)
            reader = StreamReader(io.BytesIO(f.read(size - self._chunk_end)), skip_magic=True, validate_crcs=True)
            with contextlib.suppress(Exception):  # the first damaged or cut record ends what is kept
                for record in reader.records:
                    n += isinstance(record, Message)
        return n

    def _close_file(self, quiet: bool = False) -> None:
        """Close the file; ``quiet`` after a write error, when the close's own flush of the refused bytes fails
        again (the bytes are gone either way)."""
        if self._file is None or self._file.closed:
            return
        if self._state == "open":
            self._state = "broken"
        if not (quiet or self.failure is not None):
            self._file.close()
            return
        with contextlib.suppress(OSError):
            self._file.close()


def _check_metadata(path: str | Path, name: str, data: Mapping[str, str]) -> dict[str, str]:
    """MCAP metadata is str → str; fail here with the culprit named rather than deep inside the writer."""
    bad = [k for k, v in data.items() if not isinstance(k, str) or not isinstance(v, str)]
    if not isinstance(name, str) or bad:
        raise RecordingError(path, f"metadata {name!r}: keys and values must be strings, not {bad[:5]}")
    return dict(data)
