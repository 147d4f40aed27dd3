"""`gridswarm recover`: rebuild a complete, indexed MCAP from a recording cut short (kill -9, power loss).

Everything in the whole chunks before the cut is kept — schemas, channels, messages with their original log and
publish times, attachments, metadata — and written again with a summary section and indexes.
"""

from __future__ import annotations

from pathlib import Path

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from gridswarm.coordinator.record.reader import is_complete, scan_records


def recover(damaged: Path, out: Path) -> dict[str, int]:
    """Write ``out`` from ``damaged``; returns counts of what was carried over."""
    if out.resolve() == damaged.resolve():
        raise ValueError("recover writes a new file; give another --out")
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
