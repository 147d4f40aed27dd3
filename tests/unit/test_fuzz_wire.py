"""The wire decoder fuzzed (12 500 generated cases in all): random bytes, truncated and mutated msgpack, deep
nesting, huge arrays, wrong types, NaN/inf, extreme values. Whatever arrives, `decode` returns an `Envelope` or
raises `Rejected` — nothing else; and what its compiled decoders accept (all types at once, or the one a neighbour
table expects), the plain-Python reference accepts with the very same values. The encoder (500 cases) writes what
msgpack writes, byte for byte."""

from __future__ import annotations

import math
import os

import msgpack
import msgspec
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gridswarm.agents.kuramoto import STATE
from gridswarm.batch import batch_type
from gridswarm.runtime.neighbours import NeighbourTable
from gridswarm.wire import (
    REFUSED,
    Envelope,
    Field,
    MessageType,
    Rejected,
    checked_decode,
    compiled_decode,
    decode,
    encode,
    register,
    typed_decoder,
)

pytestmark = pytest.mark.timeout(300)
# The quick subset (``pytest -m "not swarm"``) runs a fifth of each fuzz's cases; the full suite runs them all.
QUICK = os.environ.get("GRIDSWARM_QUICK_TESTS") == "1"


def cases(n: int) -> settings:
    return settings(max_examples=n // 5 if QUICK else n, deadline=None, suppress_health_check=[HealthCheck.too_slow])


scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(2**64), max_value=2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=20), st.binary(max_size=20),
)
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=5), inner,
                                                                                            max_size=5), max_leaves=30)
GOOD = msgpack.unpackb(encode(STATE.name, "kuramoto/1", 3, 0.03, {"phase": 1.0, "omega": 2.0}))


def _decode_or_reject(payload: bytes) -> Envelope | None:
    try:
        env = decode(payload)
    except Rejected:
        return None
    assert math.isfinite(env.t_sim) and env.seq >= 0
    return env


@cases(4000)
@given(st.binary(max_size=300))
def test_random_bytes(payload: bytes) -> None:
    _decode_or_reject(payload)


@cases(3000)
@given(st.integers(min_value=0, max_value=80), st.binary(min_size=1, max_size=8), st.integers(0, 80))
def test_truncated_and_mutated_envelopes(cut: int, junk: bytes, at: int) -> None:
    raw = msgpack.packb(GOOD)
    _decode_or_reject(raw[:cut])
    _decode_or_reject(raw[:at] + junk + raw[at + len(junk) :])


@cases(1000)  # each case builds a nested structure: the slowest strategy
@given(st.dictionaries(st.sampled_from(["v", "type", "src", "seq", "t_sim", "t_pub", "body"]), values, max_size=7),
       st.dictionaries(st.sampled_from(["phase", "omega", "x"]), values, max_size=3))
def test_wrong_types_and_extreme_values(envelope: dict, body: dict) -> None:
    msg = {**GOOD, **envelope}
    if "body" not in envelope:
        msg["body"] = {**GOOD["body"], **body}
    try:
        payload = msgpack.packb(msg, use_bin_type=True)
    except (OverflowError, ValueError, TypeError):
        return  # not representable in msgpack: cannot arrive on the wire either
    env = _decode_or_reject(payload)
    if env is not None:  # anything accepted is a valid kuramoto.state
        assert isinstance(env.body["phase"], float | int) and 0.0 <= env.body["phase"] <= 2 * math.pi


def test_deep_nesting_and_huge_arrays_are_rejected_cheaply() -> None:
    head = msgpack.packb({k: v for k, v in GOOD.items() if k != "body"})
    envelope = bytes([head[0] + 1]) + head[1:] + msgpack.packb("body")  # one more map entry: the body
    deep = b"\x91" * 100_000 + msgpack.packb(1.0)  # 100 000 nested one-element arrays, beyond any packer
    huge = msgpack.packb({"phase": 1.0, "omega": 1.0, "pad": [0.0] * 100_000})
    for body in (deep, huge):
        with pytest.raises(Rejected):
            decode(envelope + body)


@cases(2000)
@given(st.binary(max_size=200), st.sampled_from(["gs/r/kuramoto/2/state", "gs/r/kuramoto/99/state", "nonsense"]))
def test_the_neighbour_table_never_raises(payload: bytes, key: str) -> None:
    table = NeighbourTable(["kuramoto/1", "kuramoto/2"], [1], ["phase"], STATE.name, "state")
    table.on_sample(key, payload)
    assert table.received + table.drops.total() <= 1


# every field kind the compiled decoder takes, with bounds, beside the two types agents exchange most
KINDS = register(MessageType("test.kinds", {
    "x": Field("float", lo=-1.0, hi=2.5), "n": Field("int", lo=0, hi=9), "s": Field("str"),
    "xs": Field("floats", lo=0.0), "ns": Field("ints", hi=3), "ss": Field("strs"), "m": Field("map", lo=-5.0),
}))
GOOD_BODIES = {
    STATE.name: {"phase": 1.0, "omega": 2.0},
    batch_type(STATE).name: {"ids": ["kuramoto/1", "kuramoto/2"], "phase": [1.0, 2.0], "omega": [0.5, 0.7]},
    KINDS.name: {"x": 0.5, "n": 3, "s": "a", "xs": [0.0, 1.5], "ns": [1, 2], "ss": ["p"], "m": {"k": 1.0}},
}
field_names = st.sampled_from(sorted({f for b in GOOD_BODIES.values() for f in b} | {"extra"}))


@cases(1500)
@given(st.sampled_from(sorted(GOOD_BODIES)),
       st.dictionaries(st.sampled_from(["v", "type", "src", "seq", "t_sim", "t_pub", "extra"]), values, max_size=2),
       st.dictionaries(field_names, values | st.lists(scalars, max_size=3), max_size=3), st.booleans())
def test_the_compiled_decoder_accepts_only_what_the_reference_does(type_: str, envelope: dict, body: dict,
                                                                  drop: bool) -> None:
    msg = {**GOOD, "type": type_, "body": {**GOOD_BODIES[type_], **body}, **envelope}
    if drop and body:  # a field missing instead of replaced
        msg["body"].pop(next(iter(body)), None)
    try:
        payload = msgpack.packb(msg, use_bin_type=True)
    except (OverflowError, ValueError, TypeError):
        return
    fast = compiled_decode(payload)
    typed = _typed(type_, payload)
    assert (typed is None) == (fast is None or fast.type != type_)  # one type's decoder: that type's verdicts
    if fast is None:
        return  # the reference alone decides: nothing to compare
    reference = checked_decode(payload)  # raises if the compiled decoder let through what the reference refuses
    assert fast == reference
    assert [type(v) for v in fast.body.values()] == [type(v) for v in reference.body.values()]
    assert type(fast.t_sim) is float and fast.t_sim == reference.t_sim
    if typed is not None:
        body = msgspec.structs.asdict(typed.body)
        assert (typed.src, typed.seq, typed.t_sim, typed.t_pub, body) == reference[1:]
        assert [type(v) for v in body.values()] == [type(v) for v in reference.body.values()]


def _typed(type_: str, payload: bytes) -> msgspec.Struct | None:
    decoder = typed_decoder(type_)
    assert decoder is not None  # every type here is one the compiled decoders take
    try:
        return decoder.decode(payload)
    except REFUSED:
        return None


def test_genuine_messages_take_the_compiled_path() -> None:
    """What senders write is decoded without the Python checks (else the fast path would be dead code)."""
    for type_, body in GOOD_BODIES.items():
        payload = encode(type_, "kuramoto/1", 7, 0.07, body)
        assert compiled_decode(payload) == checked_decode(payload) == decode(payload)
        assert _typed(type_, payload) is not None
    unusual = msgpack.packb({**GOOD, "extra": {1: 2}})  # refused by both: msgpack's strict map keys
    assert compiled_decode(unusual) is None
    with pytest.raises(Rejected):
        decode(unusual)
    extra = msgpack.packb({**GOOD, "note": "hi"})  # an unknown field: the reference takes it, the compiled one not
    assert compiled_decode(extra) is None and decode(extra).body == GOOD["body"]


def test_registering_a_known_type_again_keeps_the_compiled_decoder() -> None:
    """`batch_type` registers its type on every call (each published batch): that must not rebuild the decoder."""
    decoder = _compiled_now()
    batch_type(STATE)
    register(KINDS)
    assert _compiled_now() is decoder


def _compiled_now() -> object:
    from gridswarm import wire

    return wire._compiled()[0]  # noqa: SLF001 (the cache is what is under test)


GOOD_TICK = {"k": 3, "refs": {"K": 1.5}, "lost": ["kuramoto/2"],
             "board": {"state": {"seq": b"\0" * 16, "t_pub": b"\1" * 16, "values": {"phase": b"\2" * 16}}}}
entries = st.fixed_dictionaries({}, optional={"seq": values, "t_pub": values, "values": values, "extra": values})


@cases(1000)
@given(st.dictionaries(st.sampled_from(["v", "src", "seq", "t_sim", "t_pub", "extra"]), values, max_size=2),
       st.dictionaries(st.sampled_from(["k", "refs", "lost", "board", "extra"]), values, max_size=2),
       st.dictionaries(st.sampled_from(["state", "other"]), entries | values, max_size=2),
       st.sets(st.sampled_from(["lost", "board"])))
def test_the_agents_tick_decoder_accepts_only_what_the_reference_does(envelope: dict, body: dict, board: dict,
                                                                    absent: set[str]) -> None:
    """The tick with its board, every agent's every step, decoded straight into structs: what that accepts, the
    reference accepts with the same values — optional fields absent included."""
    from gridswarm.state_board import tick_decoder

    tick = {**GOOD_TICK, "board": {**GOOD_TICK["board"], **board}, **body}
    msg = {**GOOD, "type": "coord.tick", "src": "coordinator",
           "body": {f: v for f, v in tick.items() if f not in absent}, **envelope}
    try:
        payload = msgpack.packb(msg, use_bin_type=True)
    except (OverflowError, ValueError, TypeError):
        return
    try:
        fast = tick_decoder().decode(payload)
    except REFUSED:
        return  # the reference alone decides
    reference = checked_decode(payload)  # raises if the compiled decoder let through what the reference refuses
    got = {f: v for f, v in msgspec.structs.asdict(fast.body).items() if v is not msgspec.UNSET}
    if "board" in got:
        got["board"] = {ch: msgspec.structs.asdict(e) for ch, e in got["board"].items()}
    assert (fast.src, fast.seq, fast.t_sim, fast.t_pub, got) == reference[1:]
    assert [type(v) for v in got.values()] == [type(v) for v in reference.body.values()]


def test_a_genuine_tick_takes_the_agents_compiled_path() -> None:
    from gridswarm.state_board import BoardColumns, tick_decoder

    env = tick_decoder().decode(encode("coord.tick", "coordinator", 3, 0.03, GOOD_TICK))
    assert env.body.lost == ["kuramoto/2"] and isinstance(env.body.board["state"], BoardColumns)
    bare = tick_decoder().decode(encode("coord.tick", "coordinator", 0, 0.0, {"k": 0, "refs": {}}))
    assert bare.body.board is msgspec.UNSET and bare.body.lost is msgspec.UNSET


def _packed_or_error(pack, obj) -> bytes | type:
    try:
        return pack(obj)
    except (TypeError, OverflowError) as exc:
        return type(exc)


@cases(500)
@given(st.text(max_size=20), st.text(max_size=20), st.integers(min_value=0, max_value=2**64 - 1),
       st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=0, max_value=2**63 - 1),
       st.dictionaries(st.text(max_size=8), values, max_size=6))
def test_encode_writes_exactly_what_msgpack_writes(type_: str, src: str, seq: int, t_sim: float, t_pub: int,
                                                   body: dict) -> None:
    """`encode` packs with msgspec for speed; its bytes must stay msgpack's, byte for byte — the recorder, the
    viewers and every other reader take them as msgpack wrote them — and it must fail where msgpack fails."""
    envelope = {"v": 1, "type": type_, "src": src, "seq": seq, "t_sim": t_sim, "t_pub": t_pub, "body": body}
    want = _packed_or_error(lambda e: msgpack.packb(e, use_bin_type=True), envelope)
    assert _packed_or_error(lambda _: encode(type_, src, seq, t_sim, body, t_pub), None) == want


def test_encode_packs_numpy_scalars_as_msgpack_does() -> None:
    """A numpy float64 is a float to msgpack (a subclass); an int64 is not an int, and both refuse it."""
    body = {"x": np.float64(0.25), "k": 3}
    assert encode("t", "a", 1, 0.0, body, 7) == msgpack.packb(
        {"v": 1, "type": "t", "src": "a", "seq": 1, "t_sim": 0.0, "t_pub": 7, "body": body}, use_bin_type=True)
    with pytest.raises(TypeError):
        encode("t", "a", 1, 0.0, {"k": np.int64(3)}, 7)
