"""``gridswarm export``: a recording re-written in another message encoding, for tools that cannot read msgpack.

The messages go through `McapRecorder` again, so the copy has the recorder's layout — one channel per key, a
schema per type (jsonschema for json, a FileDescriptorSet for protobuf), zstd chunks, the same log and publish
times, sequence numbers, metadata and attachments. Payloads the recorder had rejected (``<key>#rejected``) are
no message of any schema: they are left out and counted.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

from gridswarm import messages  # noqa: F401  (registers the runtime's own types: ticks, status, links …)
from gridswarm.batch import batch_type
from gridswarm.coordinator.record.mcap_writer import McapRecorder
from gridswarm.coordinator.record.reader import RecordingError, attachment_records, iter_messages, metadata
from gridswarm.errors import UnknownFamilyError
from gridswarm.family import family
from gridswarm.wire import message_type

PROGRESS_S = 1.0  # a progress line on a terminal at most this often


def _register_types(path: Path) -> None:
    """Validating the messages again needs their types: the recorded family's, single and batched."""
    name = metadata(path).get("gridswarm.run", {}).get("family")
    if not name:
        return
    try:
        fam = family(name)
    except UnknownFamilyError as exc:
        raise RecordingError(path, f"cannot export: {exc}") from None
    for mt in fam.channels.values():
        batch_type(mt)


def export(src: Path, dst: Path, encoding: str) -> dict[str, Any]:
    """Write ``src`` as ``dst`` in ``encoding``; returns counts."""
    if dst.resolve() == src.resolve():
        raise RecordingError(dst, "the export would overwrite the recording it reads: give another -o")
    _register_types(src)
    t0 = time.perf_counter()
    attachments = [(a.name, a.media_type, a.data) for a in attachment_records(src)]
    written = left_out = 0
    shown = time.monotonic()
    with McapRecorder(dst, metadata=metadata(src), attachments=attachments, encoding=encoding) as rec:
        for m in iter_messages(src):
            if m.envelope is None:
                left_out += 1
                continue
            try:
                message_type(m.envelope.type)
            except KeyError:
                raise RecordingError(src, f"message type {m.envelope.type!r} on {m.topic} is not known to this "
                                          "gridswarm (is its device family installed?)") from None
            rec.add(m.topic, m.raw, m.log_time_ns)
            written += 1
            if sys.stderr.isatty() and time.monotonic() - shown >= PROGRESS_S:
                shown = time.monotonic()
                print(f"\rexported {written} messages …", end="", file=sys.stderr, flush=True)
        stats = rec.stats()
    if sys.stderr.isatty() and written:
        print("\r", end="", file=sys.stderr)
    return {"out": str(dst), "encoding": encoding, "messages": written, "keys": len(stats["messages"]),
            "rejected_left_out": left_out, "bytes": dst.stat().st_size, "seconds": round(time.perf_counter() - t0, 3)}
