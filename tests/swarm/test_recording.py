"""The MCAP recorder and its reader: layout, rejected payloads, metadata, and surviving kill -9 and SIGTERM."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import msgpack
import numpy as np
import pytest
import support
import zstandard
from mcap.reader import make_reader
from mcap.stream_reader import CRCValidationError

from gridswarm.agents.kuramoto import STATE  # registers kuramoto.state
from gridswarm.coordinator.record.mcap_writer import McapRecorder
from gridswarm.coordinator.record.reader import (
    RAW,
    RecordingError,
    attachments,
    is_complete,
    iter_messages,
    metadata,
    trajectories,
)
from gridswarm.messages import TICK
from gridswarm.wire import encode

pytestmark = pytest.mark.timeout(60)

T0 = 1_700_000_000_000_000_000  # ns since the epoch


def state(src: str, seq: int, phase: float = 1.0) -> bytes:
    return encode(STATE.name, src, seq, 0.1 * seq, {"phase": phase, "omega": 2.0}, t_pub=T0 + seq)


def tick(k: int) -> bytes:
    return encode(TICK.name, "coordinator", k, 0.1 * k, {"k": k, "refs": {"K": 1.5}}, t_pub=T0 + k)


@pytest.fixture
def recorded(tmp_path: Path) -> Path:
    """A small finished recording: two agents, the coordinator's ticks, two bad payloads."""
    path = tmp_path / "run.mcap"
    with McapRecorder(path, metadata={"gridswarm.run": {"run_id": "r1", "seed": "7"}}) as rec:
        for k in range(20):
            assert rec.add("gs/r1/a1/state", state("a1", k), T0 + 1000 + k)
            assert rec.add("gs/r1/a2/state", state("a2", k, phase=2.0), T0 + 1000 + k)
            assert rec.add("gs/r1/coord/tick", tick(k), T0 + 1000 + k)
        assert not rec.add("gs/r1/a1/state", b"\xc1 not msgpack", T0 + 5000)
        assert not rec.add("gs/r1/a2/state", state("a2", 99, phase=7.0), T0 + 5001)  # phase outside [0, 2π]
        stats = rec.stats()
    assert stats["messages"] == {"gs/r1/a1/state": 20, "gs/r1/a2/state": 20, "gs/r1/coord/tick": 20}
    assert stats["total"] == 60
    assert stats["rejected"] == {"malformed": 1, "out_of_range": 1}
    return path


def test_layout_channel_per_key_msgpack_with_one_jsonschema_per_type(recorded: Path) -> None:
    with open(recorded, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        assert reader.get_header().library.startswith("gridswarm ")
        by_topic = {c.topic: c for c in summary.channels.values()}
        assert set(by_topic) == {
            "gs/r1/a1/state",
            "gs/r1/a2/state",
            "gs/r1/coord/tick",
            "gs/r1/a1/state#rejected",
            "gs/r1/a2/state#rejected",
        }
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {"kuramoto.state", "coord.tick"}
        assert {s.encoding for s in schemas.values()} == {"jsonschema"}
        assert by_topic["gs/r1/a1/state"].schema_id == by_topic["gs/r1/a2/state"].schema_id
        for topic, channel in by_topic.items():
            rejected = topic.endswith("#rejected")
            assert channel.message_encoding == (RAW if rejected else "msgpack")
            assert (channel.schema_id == 0) == rejected
        assert summary.statistics is not None and summary.statistics.message_count == 62

        checked = 0
        for schema, _channel, message in reader.iter_messages():
            if schema is None:
                continue
            body = msgpack.unpackb(message.data)
            jsonschema.validate(body, json.loads(schema.data))
            assert message.publish_time == body["t_pub"] and message.sequence == body["seq"]
            checked += 1
        assert checked == 60


def test_stored_schema_rejects_what_the_wire_rejects(recorded: Path) -> None:
    with open(recorded, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    schema = next(json.loads(s.data) for s in summary.schemas.values() if s.name == "kuramoto.state")
    bad = msgpack.unpackb(state("a1", 0, phase=7.0))
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


def test_iter_messages_round_trip_and_topic_glob(recorded: Path) -> None:
    msgs = list(iter_messages(recorded, topics="gs/r1/a1/*"))
    assert [m.topic for m in msgs] == ["gs/r1/a1/state"] * 20 + ["gs/r1/a1/state#rejected"]
    first = msgs[0]
    assert first.envelope is not None and first.raw == state("a1", 0)
    assert (first.envelope.src, first.envelope.seq, first.envelope.body["phase"]) == ("a1", 0, 1.0)
    assert (first.log_time_ns, first.publish_time_ns) == (T0 + 1000, T0)
    assert list(iter_messages(recorded, topics="nothing/*")) == []
    assert len(list(iter_messages(recorded))) == 62


def test_rejected_payloads_are_kept_verbatim(recorded: Path) -> None:
    rejected = [m for m in iter_messages(recorded) if m.envelope is None]
    assert [(m.topic, m.raw) for m in rejected] == [
        ("gs/r1/a1/state#rejected", b"\xc1 not msgpack"),
        ("gs/r1/a2/state#rejected", state("a2", 99, phase=7.0)),
    ]
    assert rejected[0].publish_time_ns == rejected[0].log_time_ns == T0 + 5000


def test_trajectories_per_source_in_seq_order(tmp_path: Path) -> None:
    path = tmp_path / "t.mcap"
    with McapRecorder(path) as rec:
        for seq in (2, 0, 1, 1, 3):  # out of order, one redelivered
            rec.add("a1", state("a1", seq, phase=0.5 * seq), T0 + seq)
        rec.add("a2", state("a2", 0, phase=3.0), T0)
        rec.add("tick", tick(0), T0)
    traj = trajectories(path, "kuramoto.state", "phase")
    assert set(traj) == {"a1", "a2"}
    np.testing.assert_array_equal(traj["a1"].seq, [0, 1, 2, 3])
    np.testing.assert_allclose(traj["a1"].value, [0.0, 0.5, 1.0, 1.5])
    np.testing.assert_allclose(traj["a1"].t_sim, [0.0, 0.1, 0.2, 0.3])
    assert traj["a1"].value.dtype == np.float64 and traj["a1"].seq.dtype == np.int64
    assert len(traj["a2"]) == 1
    assert trajectories(path, "no.such.type", "phase") == {}
    with pytest.raises(RecordingError, match=r"no kuramoto\.state message has a field 'nope'"):
        trajectories(path, "kuramoto.state", "nope")


def test_metadata_and_attachments_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "m.mcap"
    scenario = b'[run]\nname = "r1"\n'
    rec = McapRecorder(
        path, metadata={"gridswarm.run": {"seed": "7"}}, attachments=[("scenario.toml", "application/toml", scenario)]
    )
    rec.add_metadata("early", {"a": "1"})  # before start: joins the initial records
    with rec:
        rec.add("a1", state("a1", 0), T0)
        rec.add_metadata("gridswarm.end", {"state": "done"})
        with pytest.raises(RecordingError, match="keys and values must be strings"):
            rec.add_metadata("bad", {"n": 3})  # type: ignore[dict-item]
    assert metadata(path) == {"gridswarm.run": {"seed": "7"}, "early": {"a": "1"}, "gridswarm.end": {"state": "done"}}
    assert attachments(path) == {"scenario.toml": scenario}
    with open(path, "rb") as f:
        (att,) = make_reader(f).iter_attachments()
    assert att.media_type == "application/toml"


def test_lifecycle_finish_is_idempotent_and_late_messages_are_dropped(tmp_path: Path) -> None:
    path = tmp_path / "l.mcap"
    rec = McapRecorder(path)
    with pytest.raises(RecordingError):
        rec.add("a1", state("a1", 0), T0)  # not started: the file does not exist yet
    rec.start()
    assert rec.add("a1", state("a1", 2**32 + 5), T0)
    rec.finish()
    rec.finish()
    assert not rec.add("a1", state("a1", 1), T0)
    assert rec.stats()["dropped"] == 1 and rec.stats()["state"] == "finished"
    assert is_complete(path)
    with open(path, "rb") as f:
        ((_, _, message),) = make_reader(f).iter_messages()
    assert message.sequence == 5  # MCAP's sequence is uint32; the envelope keeps the full seq
    (msg,) = iter_messages(path)
    assert msg.envelope is not None and msg.envelope.seq == 2**32 + 5
    with pytest.raises(RecordingError):
        McapRecorder(path, chunk_bytes=0)
    with pytest.raises(RecordingError):
        McapRecorder(path, flush_s=math.nan)


def test_an_exception_inside_the_writer_stops_writing_and_keeps_the_flushed_chunks(tmp_path: Path) -> None:
    """A key that cannot be encoded fails halfway through mcap's channel record, leaving its chunk half-built."""
    path = tmp_path / "b.mcap"
    with McapRecorder(path, flush_s=1e9) as rec:
        for seq in range(10):
            rec.add("a1", state("a1", seq), T0 + seq)
        rec.flush()
        rec.add("a1", state("a1", 10), T0 + 10)
        with pytest.raises(UnicodeEncodeError):
            rec.add("bad\ud800key", state("a1", 11), T0 + 11)
        assert not rec.add("a1", state("a1", 12), T0 + 12)
        assert rec.stats()["state"] == "broken"
    assert rec.stats()["state"] == "broken" and rec.stats()["dropped"] == 1
    assert not is_complete(path)
    assert [m.envelope.seq for m in iter_messages(path) if m.envelope] == list(range(10))


def test_size_cut_chunks_reach_the_disk_before_finish(tmp_path: Path) -> None:
    """With the time flush out of the way, chunks cut by size must still be readable from a copy taken mid-run."""
    path, copy = tmp_path / "s.mcap", tmp_path / "copy.mcap"
    with McapRecorder(path, chunk_bytes=2048, flush_s=1e9) as rec:
        for seq in range(500):
            rec.add("a1", state("a1", seq), T0 + seq)
        shutil.copyfile(path, copy)
        assert rec.stats()["file_bytes"] > 2048
    assert not is_complete(copy)
    seqs = [m.envelope.seq for m in iter_messages(copy) if m.envelope is not None]
    assert 400 < len(seqs) < 500 and seqs == list(range(len(seqs)))
    assert len(list(iter_messages(path))) == 500


def test_truncation_at_every_length_reads_a_clean_prefix(recorded: Path, tmp_path: Path) -> None:
    """Cutting a file anywhere yields a prefix of its messages, never an exception."""
    data = recorded.read_bytes()
    full = [m.raw for m in iter_messages(recorded)]
    cut = tmp_path / "cut.mcap"
    seen = set()
    for n in range(0, len(data), 7):
        cut.write_bytes(data[:n])
        got = [m.raw for m in iter_messages(cut)]
        assert got == full[: len(got)]
        seen.add(len(got))
    assert seen >= {0, len(full)}


@pytest.mark.parametrize("where", [0.3, 0.5, 0.9])
def test_damaged_chunk_is_an_error_not_a_truncation(recorded: Path, tmp_path: Path, where: float) -> None:
    """Only the tail may be missing quietly; a whole chunk that does not check out is reported."""
    with open(recorded, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    (chunk,) = summary.chunk_indexes
    data = bytearray(recorded.read_bytes())
    data[chunk.chunk_start_offset + int(where * chunk.chunk_length)] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data[:-100]))  # no footer: the linear reader is used
    with pytest.raises((CRCValidationError, zstandard.ZstdError)):
        list(iter_messages(bad))


CHILD = """
import json, signal, sys, time
import gridswarm.agents.kuramoto
from gridswarm.coordinator.record.mcap_writer import McapRecorder
from gridswarm.wire import encode

path, mode = sys.argv[1], sys.argv[2]
stop = False

class Stop(Exception):
    pass

def on_term(signum, frame):
    global stop
    if mode == "raise":
        raise Stop
    stop = True

signal.signal(signal.SIGTERM, on_term)
added = 0
try:
    with McapRecorder(path, flush_s=0.05) as rec:
        print("started", flush=True)
        while not stop:
            payload = encode("kuramoto.state", "a1", added, 0.01 * added, {"phase": 1.0, "omega": 1.0})
            if rec.add("gs/r/a1/state", payload, time.time_ns()):
                added += 1
            if added % 10 == 0:
                print(added, flush=True)
            time.sleep(0.001)
except Stop:
    pass
print(json.dumps({"added": added, "state": rec.stats()["state"]}), flush=True)
"""


MIN_ADDED = 300  # messages the child must have added before it is signalled, however loaded the machine is


def _child(path: Path, mode: str) -> tuple[subprocess.Popen[str], int]:
    """Start a writer child; return it after ≥ 1.5 s and ≥ MIN_ADDED messages, with the last count it reported."""
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), mode], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stderr is not None
    line = proc.stdout.readline()
    assert line.strip() == "started", line + proc.stderr.read()
    t0, reported = time.monotonic(), 0
    while reported < MIN_ADDED or time.monotonic() - t0 < 1.5:
        reported = int(proc.stdout.readline())
    return proc, reported


def _seqs(path: Path) -> list[int]:
    return [m.envelope.seq for m in iter_messages(path) if m.envelope is not None]


def test_kill_9_keeps_every_flushed_chunk(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc, last_reported = _child(path, "flag")
    os.kill(proc.pid, signal.SIGKILL)
    out, _ = proc.communicate(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    last_reported = max([last_reported, *map(int, out.split())])
    assert not is_complete(path)
    seqs = _seqs(path)
    assert seqs == list(range(len(seqs)))
    # the open chunk holds at most flush_s / 1 ms + 1 messages; everything before it must be on disk
    assert len(seqs) >= last_reported - 60, (len(seqs), last_reported)


@pytest.mark.parametrize("mode", ["flag", "raise"])
def test_sigterm_then_finish_gives_a_complete_file(tmp_path: Path, mode: str) -> None:
    path = tmp_path / f"term-{mode}.mcap"
    proc, _ = _child(path, mode)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    report = json.loads(out.strip().splitlines()[-1])
    seqs = _seqs(path)
    assert seqs == list(range(len(seqs))) and report["added"] >= MIN_ADDED
    if mode == "flag":  # the handler only flags: the loop ends between adds
        assert report["state"] == "finished" and is_complete(path)
        assert len(seqs) == report["added"]
    elif report["state"] == "finished":  # the raise landed outside the writer (the usual case)
        assert is_complete(path) and report["added"] <= len(seqs) <= report["added"] + 1
    else:  # it landed inside the writer: closed without a footer, like a kill
        assert not is_complete(path) and len(seqs) >= report["added"] - 60


def test_recovery_keeps_every_message_of_every_whole_chunk(tmp_path: Path) -> None:
    killed = tmp_path / "killed.mcap"
    proc, _ = _child(killed, "flag")
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=10)
    readable = _seqs(killed)
    assert not is_complete(killed) and len(readable) > 100
    out = tmp_path / "recovered.mcap"
    proc = support.gridswarm("recover", str(killed), "--out", str(out))
    assert f'"messages": {len(readable)}' in proc.stdout
    assert is_complete(out)
    assert _seqs(out) == readable  # every message of the whole chunks, in order
    original = [(m.topic, m.log_time_ns, m.publish_time_ns, m.raw) for m in iter_messages(killed)]
    assert [(m.topic, m.log_time_ns, m.publish_time_ns, m.raw) for m in iter_messages(out)] == original
