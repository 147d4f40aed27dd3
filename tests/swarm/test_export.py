"""Recordings for other tools: `gridswarm export --encoding protobuf|json` and `record.encoding`, read back with no
gridswarm code — the official MCAP reader with `mcap-protobuf-support`'s decoder, `json` + `jsonschema`, and Rerun's
own MCAP loader (`rerun mcap convert`, read with the Rerun SDK) — must hold the original recording's values.

The originals are read with the MCAP reader and msgpack alone, so both sides of every comparison are independent of
the code under test. Runs: ch. 2 (two inverters, DAPI) and ch. 4 (Kundur, four generators), lockstep, so the
coordinator's ticks (a map of references, the board as an `any` field), status and link reports are in them too.
"""

from __future__ import annotations

import base64
import json
import subprocess
from pathlib import Path
from typing import Any

import jsonschema
import msgpack
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from screens import need
from support import SCENARIOS, gridswarm, summary

pytestmark = pytest.mark.timeout(180)
RUNS = {"ch2": "ch2_nominal.toml", "ch4": "ch4_kundur.toml"}
Row = tuple[str, int, int, dict[str, Any]]  # topic, log time, publish time, envelope


@pytest.fixture(scope="module", params=sorted(RUNS))
def recording(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp(request.param)
    gridswarm("run", str(SCENARIOS / RUNS[request.param]), "--mode", "lockstep", "--out", str(out),
              "--set", "run.duration=1.0")
    return out / "run.mcap"


def _original(path: Path) -> list[Row]:
    with path.open("rb") as f:
        return [(c.topic, m.log_time, m.publish_time, msgpack.unpackb(m.data))
                for _, c, m in make_reader(f).iter_messages(log_time_order=False) if c.message_encoding == "msgpack"]


def _export(recording: Path, encoding: str) -> Path:
    out = recording.with_name(f"run.{encoding}.mcap")
    done = json.loads(gridswarm("export", str(recording), "--encoding", encoding, "-o", str(out)).stdout)
    assert done["messages"] == len(_original(recording)) and done["rejected_left_out"] == 0
    return out


def _from_protobuf(msg: Any) -> dict[str, Any]:
    """A decoded protobuf message as the envelope map (`any` fields arrive as msgpack bytes)."""
    body: dict[str, Any] = {}
    for field, value in msg.body.ListFields():
        if field.message_type is not None and field.message_type.GetOptions().map_entry:
            body[field.name] = dict(value)
        elif field.is_repeated:
            body[field.name] = list(value)
        else:
            body[field.name] = value
    return {"v": msg.v, "type": msg.type, "src": msg.src, "seq": msg.seq, "t_sim": msg.t_sim, "t_pub": msg.t_pub,
            "body": body}


def _same_body(original: dict[str, Any], decoded: dict[str, Any]) -> bool:
    """Equal field for field; a proto3 field holding its default (0, "", []) is not on the wire, so it may be
    absent from what was decoded — then the original must hold exactly that default."""
    for name, value in original.items():
        got = decoded.get(name, type(value)())
        if isinstance(got, bytes) and not isinstance(value, bytes):  # an `any` field: msgpack, as on the wire
            got = msgpack.unpackb(got)
        if got != value:
            return False
    return set(decoded) <= set(original)


def test_protobuf_export_decodes_field_for_field_with_the_official_decoder(recording: Path) -> None:
    exported = _export(recording, "protobuf")
    with exported.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        got = [(c.topic, m.log_time, m.publish_time, _from_protobuf(proto))
               for s, c, m, proto in reader.iter_decoded_messages(log_time_order=False)]
        schemas = {s.name: s.encoding for s in reader.get_summary().schemas.values()}
    original = _original(recording)
    assert len(got) == len(original) and set(schemas.values()) == {"protobuf"}
    for (topic, log, pub, env), (t2, log2, pub2, env2) in zip(original, got, strict=True):
        assert (topic, log, pub) == (t2, log2, pub2)
        assert {k: v for k, v in env.items() if k != "body"} == {k: v for k, v in env2.items() if k != "body"}
        assert _same_body(env["body"], env2["body"]), (topic, env, env2)
    kinds = {env["type"] for _, _, _, env in original}
    assert {"coord.tick", "agent.links", "agent.status", "coord.status"} <= kinds  # the runtime's types too


def test_json_export_validates_against_its_schemas_and_equals_the_original(recording: Path) -> None:
    exported = _export(recording, "json")
    validators: dict[int, Any] = {}
    got = []
    with exported.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            if schema.id not in validators:
                spec = json.loads(schema.data)
                validators[schema.id] = jsonschema.validators.validator_for(spec)(spec)
            instance = json.loads(message.data)
            validators[schema.id].validate(instance)
            got.append((channel.topic, message.log_time, message.publish_time, instance))
    assert got == [(t, log, pub, _bytes_as_base64(env)) for t, log, pub, env in _original(recording)]


def _bytes_as_base64(value: Any) -> Any:
    """JSON has no byte strings; the export writes them (the lockstep board's columns) as {"base64": …}."""
    if isinstance(value, bytes):
        return {"base64": base64.b64encode(value).decode()}
    if isinstance(value, dict):
        return {k: _bytes_as_base64(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_bytes_as_base64(v) for v in value]
    return value


def test_rerun_mcap_loader_decodes_the_protobuf_export_into_numeric_columns(recording: Path) -> None:
    from rerun.chunk import RrdReader

    rrd = recording.with_name("loaded.rrd")
    subprocess.run([need("rerun", "rerun-sdk"), "mcap", "convert", str(_export(recording, "protobuf")), "-o", str(rrd)],
                   check=True, capture_output=True, timeout=120)
    state = {(t, log): env["body"] for t, log, _, env in _original(recording)
             if env["type"].split(".")[0] in ("inverter", "generator")}
    loaded: dict[tuple[str, int], dict[str, Any]] = {}
    for chunk in RrdReader(rrd).stream():
        batch = chunk.to_record_batch()
        column = next((n for n in batch.schema.names if n.endswith(":message")), None)
        if column is None or not chunk.entity_path.startswith("/gs/"):
            continue
        log = batch.column("message_log_time").cast("int64").to_numpy()
        bodies = batch.column(column).flatten().field("body").to_pylist()
        for t, body in zip(log.tolist(), bodies, strict=True):
            loaded[(chunk.entity_path.removeprefix("/"), t)] = body
    assert state and state.keys() <= loaded.keys()
    for where, body in state.items():
        for name, value in body.items():  # every field, numbers as numbers
            assert np.array_equal(np.asarray(loaded[where][name], dtype=float), np.asarray(value, dtype=float)), where


def test_a_run_recorded_as_protobuf_directly_reads_back_and_reports(tmp_path: Path) -> None:
    out = tmp_path / "pb"
    gridswarm("run", str(SCENARIOS / RUNS["ch4"]), "--mode", "lockstep", "--out", str(out), "--set",
              "run.duration=1.0", "--set", 'record.encoding="protobuf"')
    assert summary(out)["recorder"]["missing"] == {}
    with (out / "run.mcap").open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = [_from_protobuf(p) for _, c, _, p in reader.iter_decoded_messages() if "#" not in c.topic]
    assert len(decoded) == summary(out)["recorder"]["recorded"]
    assert {e["type"] for e in decoded} >= {"generator.phys", "coord.tick"}
    report = json.loads(gridswarm("report", str(out / "run.mcap"), "-o", str(tmp_path / "report"), "--json").stdout)
    assert report["agents"] and all(a["steps"] > 0 for a in report["agents"])
