"""The lockstep state board: the coordinator's tick carries the coupled values, and lockstep stays the engine."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import SCENARIOS

from gridswarm.config.scenario import load_scenario
from gridswarm.errors import ConfigError, StepTimeoutError
from gridswarm.state_board import BoardInbox, board_entry, exchange_of
from gridswarm.wire import DropCounter

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def kuramoto() -> Path:
    return SCENARIOS / "kuramoto.toml"


def test_the_board_is_chosen_only_where_it_applies(kuramoto: Path) -> None:
    assert exchange_of(load_scenario(kuramoto, ["run.mode=lockstep"]), impaired=False) == "board"
    assert exchange_of(load_scenario(kuramoto, ["run.mode=realtime"]), impaired=False) == "mesh"
    assert exchange_of(load_scenario(kuramoto, ["run.mode=lockstep"]), impaired=True) == "mesh"
    assert exchange_of(load_scenario(kuramoto, ["launch.exchange=mesh"]), impaired=False) == "mesh"
    with pytest.raises(ConfigError, match=r"launch\.exchange.*mode is realtime"):
        exchange_of(load_scenario(kuramoto, ["run.mode=realtime", "launch.exchange=board"]), impaired=False)
    with pytest.raises(ConfigError, match="per receiving agent"):
        exchange_of(load_scenario(kuramoto, ["launch.exchange=board"]), impaired=True)


def _inbox(drops: DropCounter) -> BoardInbox:
    listens = np.array([[False, True, True, False]])  # agent a/0 listens to a/1 and a/2
    return BoardInbox([f"a/{i}" for i in range(4)], listens, ["x"], "state", drops, "coord/0")


def test_stale_and_lost_values_are_masked_out() -> None:
    inbox = _inbox(DropCounter())
    seq, t_pub = np.array([4, 4, 3, 4]), np.full(4, 1_000_000)
    inbox.on_board(5, board_entry(seq, t_pub, {"x": np.array([0.0, 1.0, 2.0, 3.0])}), recv_ns=3_000_000)
    u, mask = inbox.inputs_at(4, timeout_s=1.0)
    assert u["x"].tolist() == [[0.0, 1.0, 2.0, 3.0]]
    assert mask.tolist() == [[False, True, False, False]]  # a/2's value is of step 3: not fresh
    inbox.forget(["a/1"])
    assert not inbox.inputs_at(4, timeout_s=1.0)[1].any()
    report = inbox.link_report(0)
    assert report["src"] == ["a/1", "a/2"] and report["received"] == [1, 0]
    assert report["delay_p50_ms"] == [2.0, 0.0]


def test_a_malformed_board_is_counted_and_the_step_times_out_clearly() -> None:
    drops = DropCounter()
    inbox = _inbox(drops)
    good = board_entry(np.full(4, 0), np.zeros(4), {"x": np.zeros(4)})
    nan = {"x": np.full(4, np.nan).tobytes()}
    for bad in (None, {"values": {}}, {**good, "seq": b"\x00" * 3}, {**good, "values": nan}):
        inbox.on_board(1, bad, recv_ns=0)
    assert drops.by_reason() == {"bad_body": 3, "non_finite": 1}
    with pytest.raises(StepTimeoutError, match="coord/0"):
        inbox.inputs_at(0, timeout_s=0.05)


def test_a_board_of_10000_agents_passes_the_agents_tick_limit_and_nothing_else_does() -> None:
    import gridswarm.messages  # noqa: F401  (registers coord.tick)
    from gridswarm.state_board import parse_entry, tick_max_bytes
    from gridswarm.wire import MAX_PAYLOAD_BYTES, Rejected, decode, encode

    n, phases = 10_000, np.random.default_rng(1).random(10_000)
    entry = board_entry(np.full(n, 4), np.zeros(n, dtype=np.int64), {"phase": phases})
    tick = encode("coord.tick", "coord/0", 5, 0.05, {"k": 5, "refs": {}, "board": {"state": entry}})
    assert len(tick) > MAX_PAYLOAD_BYTES
    with pytest.raises(Rejected, match="oversize"):
        decode(tick)  # what every other message is held to
    body = decode(tick, tick_max_bytes(n, {"state": ("phase",)})).body
    assert np.array_equal(parse_entry(body["board"]["state"], n, ["phase"])[2]["phase"], phases)


def test_link_statistics_count_what_each_column_lost_and_ignore_repeated_ticks() -> None:
    inbox = _inbox(DropCounter())
    for k, seq in [(1, [0, 0, 0, 0]), (2, [1, 0, 1, 1]), (3, [2, 0, 2, 2]), (4, [3, 3, 3, 3]), (4, [3, 3, 3, 3])]:
        inbox.on_board(k, board_entry(np.array(seq), np.zeros(4), {"x": np.zeros(4)}), recv_ns=1_000_000 * k)
    report = inbox.link_report(0)  # a/1 sent nothing fresh for steps 1 and 2; tick 4 came twice
    assert report["received"] == [2, 4] and report["lost"] == [2, 0] and inbox.received == 6


def test_delay_percentiles_are_numpys_to_the_last_bit() -> None:
    from gridswarm.state_board import nan_percentiles

    rng = np.random.default_rng(3)
    for shape in [(256, 63), (7, 5), (1, 4), (2, 3)]:
        d = rng.random(shape).astype(np.float32).astype(float) * 10
        d[rng.random(shape) < 0.3] = np.nan
        d[rng.integers(0, shape[0])] = rng.random(shape[1])  # every column has a value
        assert all(np.array_equal(ours, numpys) for ours, numpys in
                   zip(nan_percentiles(d, (50, 99)), np.nanpercentile(d, [50, 99], axis=0), strict=True))


def test_a_link_report_over_thousands_of_columns_has_numpys_percentiles_per_column() -> None:
    """The columns are taken a block at a time (no 60 MB window copy at N = 10 000): every column still gets
    numpy's percentiles of its own delays, across the block edges too."""
    n, steps = 2_600, 20
    rng = np.random.default_rng(5)
    inbox = BoardInbox([f"a/{i:04d}" for i in range(n)], np.ones((1, n), dtype=bool), ["x"], "state",
                       DropCounter(), "coord/0")
    t_pub = rng.integers(0, 5_000_000, size=(steps, n))
    delays = np.full((steps, n), np.nan)
    for k in range(1, steps + 1):
        fresh = rng.random(n) >= 0.2  # a fifth of the columns stale each step: no delay then
        inbox.on_board(k, board_entry(np.where(fresh, k - 1, k - 2), t_pub[k - 1], {"x": np.zeros(n)}),
                       recv_ns=10_000_000 * k)
        delays[k - 1, fresh] = ((10_000_000 * k - t_pub[k - 1, fresh]) / 1e6).astype(np.float32)
    report = inbox.link_report(0)
    for name, q in (("delay_p50_ms", 50), ("delay_p99_ms", 99)):
        assert np.array_equal(report[name], np.nanpercentile(delays, q, axis=0))
    assert np.array_equal(report["delay_max_ms"], np.nanmax(delays, axis=0))


def test_statistics_folded_in_bulk_equal_the_per_board_count_across_fold_and_window_edges() -> None:
    """A board's bookkeeping waits to be folded in with others (every step of every agent pays it; the reports come
    seldom): whenever a report asks — mid-batch, at a batch's edge, after the delay window wrapped — it must give
    what counting each board as it came gives."""
    n, steps = 7, 300  # > the delay window (256) and many fold batches
    rng = np.random.default_rng(11)
    listens = np.ones((1, n), dtype=bool)
    listens[0, 2] = False  # not listened: no statistics for that column
    inbox = BoardInbox([f"a/{i}" for i in range(n)], listens, ["x"], "state", DropCounter(), "coord/0")
    received, first, last, delays = np.zeros(n, int), np.full(n, -1), np.full(n, -1), []
    ask_at = {1, 31, 32, 33, 64, 100, 257, 299, 300}
    for k in range(1, steps + 1):
        fresh = rng.random(n) >= 0.25
        fresh[4] = k > 40  # a column silent at first: its first fresh step comes late
        seq, t_pub = np.where(fresh, k - 1, k - 3), rng.integers(0, 9_000_000, n)
        inbox.on_board(k, board_entry(seq, t_pub, {"x": np.zeros(n)}), recv_ns=10_000_000 * k)
        if rng.random() < 0.1:  # a repeated tick changes nothing
            inbox.on_board(k, board_entry(seq, t_pub, {"x": np.zeros(n)}), recv_ns=10_000_000 * k + 5)
        fresh &= listens[0]
        received += fresh
        last[fresh] = k - 1
        first[fresh & (first < 0)] = k - 1
        delays.append(np.where(fresh, ((10_000_000 * k - t_pub) / 1e6).astype(np.float32), np.nan))
        if k in ask_at:
            report, cols = inbox.link_report(0), [0, 1, 3, 4, 5, 6]
            window = np.array(delays[-256:])[:, cols].astype(float)  # float32 delays, percentiles in float64
            lost = np.where(received > 0, last - first + 1 - received, 0)
            assert report["received"] == received[cols].tolist() and report["lost"] == lost[cols].tolist()
            assert inbox.received == received.sum()
            seen = np.isfinite(window).any(axis=0)
            p50 = np.where(seen, np.nanpercentile(np.where(seen, window, 0), 50, axis=0), 0.0)
            assert np.array_equal(report["delay_p50_ms"], p50)
            assert np.array_equal(report["delay_max_ms"], np.where(seen, np.nanmax(np.where(seen, window, 0),
                                                                                     axis=0), 0.0))
