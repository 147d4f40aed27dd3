"""The wire: envelopes round-trip, every kind of bad message is rejected with its reason, schemas validate."""

from __future__ import annotations

import math

import jsonschema
import msgpack
import pytest

from gridswarm import messages
from gridswarm.agents.kuramoto import STATE
from gridswarm.wire import Drop, DropCounter, Rejected, decode, encode

pytestmark = pytest.mark.timeout(30)


def _raw(**changes: object) -> bytes:
    msg = {"v": 1, "type": STATE.name, "src": "kuramoto/1", "seq": 3, "t_sim": 0.03, "t_pub": 5,
           "body": {"phase": 1.0, "omega": 1.2}}
    msg.update(changes)
    return msgpack.packb(msg)


def test_round_trip() -> None:
    env = decode(encode(STATE.name, "kuramoto/2", 7, 0.07, {"phase": 2.5, "omega": -0.5}))
    assert (env.type, env.src, env.seq, env.t_sim, env.body) == (STATE.name, "kuramoto/2", 7, 0.07,
                                                                  {"phase": 2.5, "omega": -0.5})
    assert env.t_pub > 0


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"\xc1\x00garbage", Drop.MALFORMED),
        (msgpack.packb([1, 2, 3]), Drop.MALFORMED),
        (_raw(v=2), Drop.VERSION),
        (_raw(seq=-1), Drop.ENVELOPE),
        (_raw(seq=True), Drop.ENVELOPE),
        (_raw(t_pub=1.5), Drop.ENVELOPE),
        (_raw(t_sim=math.inf), Drop.NON_FINITE),
        (_raw(type="nope.state"), Drop.UNKNOWN_TYPE),
        (_raw(body={"phase": "abc", "omega": 1.0}), Drop.BODY),
        (_raw(body={"omega": 1.0}), Drop.BODY),
        (_raw(body={"phase": math.nan, "omega": 1.0}), Drop.NON_FINITE),
        (_raw(body={"phase": 9.0, "omega": 1.0}), Drop.RANGE),
        (_raw(body=[1.0]), Drop.BODY),
        (b"\x80" * 70_000, Drop.OVERSIZE),
    ],
)
def test_rejections(payload: bytes, reason: Drop) -> None:
    with pytest.raises(Rejected) as caught:
        decode(payload)
    assert caught.value.reason is reason


def test_map_fields_are_checked() -> None:
    good = encode(messages.TICK.name, "coord/0", 1, 0.0, {"k": 1, "refs": {"K": 2.0}})
    assert decode(good).body["refs"] == {"K": 2.0}
    with pytest.raises(Rejected) as caught:
        decode(encode(messages.TICK.name, "coord/0", 1, 0.0, {"k": 1, "refs": {"K": math.nan}}))
    assert caught.value.reason is Drop.NON_FINITE


def test_schema_validates_what_encode_writes() -> None:
    msg = msgpack.unpackb(encode(STATE.name, "kuramoto/1", 0, 0.0, {"phase": 0.5, "omega": 1.0}))
    jsonschema.validate(msg, STATE.json_schema())
    msg["body"]["phase"] = "x"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(msg, STATE.json_schema())


def test_drop_counter_counts_per_source_and_logs_once() -> None:
    lines: list[str] = []
    drops = DropCounter(log=lines.append)
    for _ in range(3):
        drops.count("kuramoto/9", Drop.MALFORMED)
    drops.count("kuramoto/2", Drop.NON_FINITE)
    assert drops.by_reason() == {"malformed": 3, "non_finite": 1}
    assert drops.by_source["kuramoto/9"]["malformed"] == 3
    assert len(lines) == 2
