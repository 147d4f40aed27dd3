"""`gridswarm recover`: rebuild a complete, indexed MCAP from a recording cut short (kill -9, power loss).

Everything in the whole chunks before the cut is kept — schemas, channels, messages with their original log and
publish times, attachments, metadata — and written again with a summary section and indexes.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from gridswarm.coordinator.disk import describe_room, disk_of, places_with_room
from gridswarm.coordinator.record.reader import is_complete, scan_records
from gridswarm.errors import GridswarmError


class RecoverWriteError(GridswarmError):
    """The rebuilt file did not fit where it was to go; names the disk and folders with room for it."""

    def __init__(self, out: Path, exc: OSError, needed: int) -> None:
        room = describe_room(places_with_room(needed))
        super().__init__(f"cannot write {out} ({exc.strerror or exc}) on {disk_of(out)}; nothing was left there. "
                         f"Give --out a folder with room for about {needed} bytes: {room}")


def recover(damaged: Path, out: Path) -> dict[str, int]:
    """Write ``out`` from ``damaged`` — whole or not at all (a temporary file renamed into place); returns
    counts of what was carried over. Raises `RecoverWriteError` naming the disk when it does not fit."""
    if out.resolve() == damaged.resolve():
        raise GridswarmError("recover writes a new file; give another --out")
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        counts = _rebuild(damaged, tmp)
        os.replace(tmp, out)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise RecoverWriteError(out, exc, damaged.stat().st_size) from None
    return counts


def _rebuild(damaged: Path, out: Path) -> dict[str, int]:
    counts = {"schemas": 0, "channels": 0, "messages": 0, "attachments": 0, "metadata": 0,
              "was_complete": int(is_complete(damaged))}
    schema_ids: dict[int, int] = {0: 0}
    channel_ids: dict[int, int] = {}
    with out.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="", library="gridswarm recover")
        for record in scan_records(damaged):
            if isinstance(record, Schema):
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                counts["schemas"] += 1
            elif isinstance(record, Channel):
                channel_ids[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schema_ids[record.schema_id], record.metadata
                )
                counts["channels"] += 1
            elif isinstance(record, Message):
                writer.add_message(channel_ids[record.channel_id], record.log_time, record.data, record.publish_time,
                                   record.sequence)
                counts["messages"] += 1
            elif isinstance(record, Attachment):
                writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type,
                                      record.data)
                counts["attachments"] += 1
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, record.metadata)
                counts["metadata"] += 1
        writer.finish()
    return counts
