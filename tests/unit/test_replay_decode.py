"""Vectorized decoding of recorded state messages: equal to msgpack message by message, or it declines."""

from __future__ import annotations

import numpy as np
import pytest

from gridswarm.coordinator.record.bulk import joined
from gridswarm.coordinator.record.columns import columns, state_columns
from gridswarm.wire import encode

pytestmark = pytest.mark.timeout(30)


def batch(bodies: list[dict], seqs: list[int] | None = None, type_: str = "kuramoto.state"):
    seqs = seqs if seqs is not None else list(range(len(bodies)))
    payloads = [encode(type_, "kuramoto/7", k, 0.01 * k, b, t_pub=1_700_000_000_000_000_000 + k)
                for k, b in zip(seqs, bodies, strict=True)]
    return joined("gs/r/kuramoto/7/state", payloads, list(range(len(payloads))))


def test_columns_equal_the_message_by_message_decode_across_seq_widths() -> None:
    rng = np.random.default_rng(0)
    # seq as fixint, uint8, uint16 and uint32: four payload lengths, interleaved so order must be restored
    seqs = [k + base for base in (0, 200, 60_000, 70_000) for k in range(25)]
    seqs = [seqs[i] for i in rng.permutation(len(seqs))]
    n = len(seqs)
    phase, omega = rng.uniform(0, 6, n), rng.normal(1, 0.3, n)
    bodies = [{"phase": float(p), "omega": float(w), "s": k % 2} for k, (p, w) in enumerate(zip(phase, omega,
                                                                                                strict=True))]
    b = batch(bodies, seqs)
    assert len(np.unique(b.lengths)) == 4
    cols = columns(b)
    assert cols is not None and cols.type == "kuramoto.state"
    assert np.array_equal(cols.fields["phase"], phase) and np.array_equal(cols.fields["omega"], omega)
    assert np.array_equal(cols.fields["s"], np.arange(n) % 2) and np.allclose(cols.t_sim, 0.01 * np.array(seqs))


@pytest.mark.parametrize("bodies", [
    [{"phase": 1.0, "on": True}, {"phase": 2.0, "on": False}],  # a bool that flips: not a number column
    [{"phase": 1.0}, {"phase": 2.0, "f": 0.5}],  # a field that comes and goes
    [{"ids": ["tcl/1", "tcl/2"], "T": [20.0, 21.0]}, {"ids": ["tcl/1", "tcl/2"], "T": [20.5, 21.5]}],  # a shard
    [{"x": 5}, {"x": -5}],  # a positive and a negative fixint: one length, two encodings
    [{"x": 200}, {"x": -100}],  # uint8 and int8: one length, two markers
])
def test_columns_decline_what_is_not_one_uniform_table(bodies: list[dict]) -> None:
    assert columns(batch(bodies)) is None


def test_two_message_types_on_one_key_are_not_one_table() -> None:
    one, two = batch([{"x": 1.0}]), batch([{"x": 2.0}], type_="other.state")
    both = joined(one.topic, one.payloads() + two.payloads(), [0, 1])
    assert columns(both) is None


@pytest.mark.parametrize("values", [list(range(-32, 0)), [2**40 + k for k in range(5)],
                                    [-(2**40) - k for k in range(5)], [1.5, 2, 3.25, 4]])
def test_integers_of_every_width_and_mixed_int_float_read_right(values: list[float]) -> None:
    cols = columns(batch([{"x": v} for v in values]))
    assert cols is not None and cols.fields["x"].tolist() == [float(v) for v in values]


def test_valid_applies_the_wire_checks_column_wise() -> None:
    import gridswarm.agents.kuramoto  # noqa: F401  (registers kuramoto.state: phase in [0, 2π])

    good = batch([{"phase": 0.5 * k, "omega": 1.0} for k in range(10)])
    cols = state_columns(good, validate=True)
    assert cols is not None and cols.envelope["seq"].tolist() == list(range(10))
    out_of_range = batch([{"phase": 0.5 * k, "omega": 1.0} for k in range(20)])  # phase reaches 9.5 > 2π
    assert columns(out_of_range) is not None and state_columns(out_of_range, validate=True) is None
    not_finite = batch([{"phase": 1.0, "omega": w} for w in (1.0, float("nan"))])
    assert state_columns(not_finite, validate=True) is None
    unknown = batch([{"x": 1.0}], type_="nobody.state")
    assert state_columns(unknown, validate=True) is None and state_columns(unknown, validate=False) is not None
