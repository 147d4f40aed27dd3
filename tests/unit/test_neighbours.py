"""The neighbour table in-process (unit level): lockstep history, real-time latest, link statistics, batches."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gridswarm.agents.kuramoto import STATE
from gridswarm.batch import batch_body, batch_type
from gridswarm.errors import StepTimeoutError
from gridswarm.messages import LINKS
from gridswarm.runtime.links import report_floor_bytes
from gridswarm.runtime.neighbours import NeighbourTable
from gridswarm.wire import encode

pytestmark = pytest.mark.timeout(30)
IDS = [f"kuramoto/{i}" for i in range(1, 7)]
RUN = "t"


def _key(agent: str) -> str:
    return f"gs/{RUN}/{agent}/state"


def _msg(agent: str, seq: int, phase: float) -> bytes:
    return encode(STATE.name, agent, seq, seq * 0.01, {"phase": phase, "omega": 1.0})


def _table(**kw: object) -> NeighbourTable:
    return NeighbourTable(IDS, [1, 2], ["phase"], STATE.name, "state", **kw)


def test_lockstep_reads_exactly_the_previous_step_even_when_overtaken() -> None:
    t = _table()
    for seq in (4, 5):
        t.on_sample(_key("kuramoto/2"), _msg("kuramoto/2", seq, 0.1 * seq))
        t.on_sample(_key("kuramoto/3"), _msg("kuramoto/3", seq, 0.2 * seq))
    u, heard = t.inputs_at(4, timeout_s=1)
    assert u["phase"][0, 1] == pytest.approx(0.4) and u["phase"][0, 2] == pytest.approx(0.8)
    assert heard[0].tolist() == [False, True, True, False, False, False]
    with pytest.raises(StepTimeoutError, match="kuramoto/2, kuramoto/3"):
        t.inputs_at(6, timeout_s=0.05)


def test_latest_masks_unheard_neighbours_and_ignores_non_neighbours() -> None:
    t = _table()
    t.on_sample(_key("kuramoto/2"), _msg("kuramoto/2", 0, 1.5))
    t.on_sample(_key("kuramoto/5"), _msg("kuramoto/5", 0, 2.5))  # known agent, not a neighbour
    u, heard = t.latest()
    assert heard[0].tolist() == [False, True, False, False, False, False] and u["phase"][0, 1] == 1.5
    assert t.received == 1 and t.drops.total() == 0
    seq, age = t.ages_s()["kuramoto/2"]
    assert seq == 0 and 0 <= age < 5


def test_link_statistics_count_gaps_duplicates_and_reordering() -> None:
    t = _table()
    for seq in (0, 1, 4, 4, 3):
        t.on_sample(_key("kuramoto/2"), _msg("kuramoto/2", seq, 0.0))
    report = t.link_report()
    i = report["src"].index("kuramoto/2")
    assert (report["received"][i], report["lost"][i], report["duplicated"][i], report["reordered"][i]) == (4, 1, 1, 1)
    assert t.drops.by_reason() == {"duplicate": 1}
    assert all(math.isfinite(v) for v in report["delay_p99_ms"])


def test_spoofed_source_and_foreign_batches_are_rejected() -> None:
    shards = {"kuramoto/1": IDS[:3], "kuramoto/4": IDS[3:]}
    t = _table(batches=shards)
    t.on_sample(_key("kuramoto/2"), _msg("kuramoto/3", 0, 1.0))  # src says 3 on 2's key
    bt = batch_type(STATE).name
    fields = {"phase": np.array([0.1, 0.2, 0.3]), "omega": np.ones(3)}
    t.on_sample(_key("kuramoto/4"), encode(bt, "kuramoto/4", 0, 0.0, batch_body(IDS[:3], fields)))  # not its shard
    t.on_sample(_key("kuramoto/2"), encode(bt, "kuramoto/2", 0, 0.0, batch_body(IDS[:3], fields)))  # not a leader
    assert t.drops.by_reason() == {"src_mismatch": 2, "unknown_type": 1} and t.received == 0
    t.on_sample(_key("kuramoto/1"), encode(bt, "kuramoto/1", 0, 0.0, batch_body(IDS[:3], fields)))
    u, heard = t.inputs_at(0, timeout_s=1)
    assert heard[0].tolist() == [False, True, True, False, False, False] and u["phase"][0, 2] == 0.3


def test_a_shard_hosts_link_reports_equal_each_rows_own() -> None:
    """`link_reports` (one snapshot for every row, columns read once) says for each row what `link_report` says."""
    ids = [f"kuramoto/{i}" for i in range(1, 7)]
    listens = np.array([[False, True, True, False, True, True], [True, False, False, True, True, True]])
    table = NeighbourTable(ids, listens, ["phase"], STATE.name, "state", rows=[0, 1])
    for seq in (0, 1, 3, 3, 2):  # a gap, a duplicate, a late one
        for src in ("kuramoto/3", "kuramoto/5", "kuramoto/6"):
            table.on_sample(f"gs/r/{src}/state", encode(STATE.name, src, seq, seq * 0.01, {"phase": 1.0, "omega": 1.0}))
    reports = list(table.link_reports())
    assert reports == [table.link_report(0), table.link_report(1)]
    assert list(table.link_reports([1])) == [reports[1]]
    assert reports[0]["src"] == ["kuramoto/2", "kuramoto/3", "kuramoto/5", "kuramoto/6"]
    assert reports[1]["src"] == ["kuramoto/1", "kuramoto/4", "kuramoto/5", "kuramoto/6"]
    assert reports[0]["received"] == [0, 4, 4, 4] and reports[0]["duplicated"] == [0, 1, 1, 1]
    assert reports[0]["reordered"] == [0, 1, 1, 1] and reports[0]["lost"] == [0, 0, 0, 0]


def test_a_link_reports_least_size_is_never_more_than_its_encoded_size() -> None:
    """Reports a receiver could not accept are not built, by a floor of their size: it must be a true floor
    (else a sendable report would be withheld), and close (else unsendable ones would be built after all)."""
    rng = np.random.default_rng(4)
    ids = [f"tcl/{i}" if i % 3 else f"kuramoto/{i:05d}" for i in range(1, 301)]
    listens = rng.random((5, len(ids))) < 0.6
    table = NeighbourTable(ids, listens, ["phase"], STATE.name, "state", rows=list(range(5)))
    for seq in range(3):
        for src in ids[::7]:
            table.on_sample(f"gs/r/{src}/state", encode(STATE.name, src, seq, 0.0, {"phase": 1.0, "omega": 1.0}))
    floor = report_floor_bytes(table.listens, ids)
    for row, links in enumerate(table.link_reports()):
        sent = len(encode(LINKS.name, ids[row], 1, 0.0, {**links, "channel": "state"}))
        assert floor[row] <= sent <= floor[row] + 400 + 25 * listens[row].sum()


def _stream() -> list[tuple[str, bytes]]:
    """In order, a gap, a duplicate, a late one, one older than the history, an int phase, a forged jump then the
    sender's real restart, a lie about the sender, a stranger, a non-neighbour, NaN, an extra field."""
    two, three = "kuramoto/2", "kuramoto/3"
    out = [(_key(two), _msg(two, s, 0.1 * s)) for s in (0, 1, 2, 5, 5, 4, 9, 10, 11, 12, 13, 3)]
    out += [(_key(three), encode(STATE.name, three, s, 0.0, {"phase": 2, "omega": 1.0})) for s in (0, 1)]
    out += [(_key(two), _msg(two, s, 1.0 + s % 3)) for s in (10**6, 10**6 + 1, 10**6 + 2)]
    out += [(_key(two), _msg(three, 20, 1.0)), ("gs/t/kuramoto/99/state", _msg("kuramoto/99", 0, 1.0)),
            (_key("kuramoto/5"), _msg("kuramoto/5", 0, 1.0)), (_key(three), _msg(three, 2, math.nan)),
            (_key(three), encode(STATE.name, three, 3, 0.0, {"phase": 1.0, "omega": 1.0, "x": 1.0}))]
    return out


def test_the_fast_path_leaves_the_table_as_the_full_checks_do() -> None:
    """A neighbour's state as senders write it skips the Envelope and the Python checks; whatever it refuses takes
    the full path. Fed the same stream, a table with the fast path and one without end up the same."""
    from unittest import mock

    fast, full = _table(), _table()
    full._typed = None  # noqa: SLF001 (the full path alone, as in a signed run)
    with mock.patch.object(fast, "_on_sample_checked", wraps=fast._on_sample_checked) as checked:  # noqa: SLF001
        for key, payload in _stream():
            fast.on_sample(key, payload)
            full.on_sample(key, payload)
    assert fast.received == full.received == 16
    assert fast.drops.by_reason() == full.drops.by_reason() == {
        "duplicate": 1, "seq_jump": 1, "src_mismatch": 1, "unknown_source": 1, "non_finite": 1}
    counts = ("src", "received", "lost", "duplicated", "reordered")  # delays are each table's own clock readings
    assert [fast.link_report()[c] for c in counts] == [full.link_report()[c] for c in counts]
    assert fast.ages_s().keys() == full.ages_s().keys()
    for got, want in zip(fast.latest(), full.latest(), strict=True):
        np.testing.assert_array_equal(got if isinstance(got, np.ndarray) else got["phase"],
                                      want if isinstance(want, np.ndarray) else want["phase"])
    # kuramoto/2 after its restart; kuramoto/3's message with an extra field (the full path takes it)
    assert fast.latest()[0]["phase"][0, 1:3].tolist() == [1.0 + (10**6 + 2) % 3, 1.0]
    # the full path ran only for what the fast one refused or judged unusual: not for the 10 plain in-order states
    assert 0 < checked.call_count < len(_stream()) - 10


def _same_table(a: NeighbourTable, b: NeighbourTable) -> None:
    assert a.received == b.received and a.drops.by_reason() == b.drops.by_reason()
    counts = ("src", "received", "lost", "duplicated", "reordered")
    assert [a.link_report()[c] for c in counts] == [b.link_report()[c] for c in counts]
    (ua, ma), (ub, mb) = a.latest(), b.latest()
    np.testing.assert_array_equal(ua["phase"], ub["phase"])
    np.testing.assert_array_equal(ma, mb)
    assert {j: s for j, (s, _) in a.ages_s().items()} == {j: s for j, (s, _) in b.ages_s().items()}


@pytest.mark.parametrize("cut", [1, 3, 7, 100])
def test_a_drain_in_bulk_leaves_the_table_as_one_sample_at_a_time_does(cut: int) -> None:
    """`Intake.drain` hands a step's samples over at once: stored under one lock, what the fast path refuses
    judged in its place in the order — the seq window's verdicts (jump, restart, duplicate) depend on it."""
    three = "kuramoto/3"  # its states so far took the full path; these two the fast one, and only after them
    tail = [(_key(three), _msg(three, s, 0.5)) for s in (4, 5)]
    stream = [(key, payload, None, 1_000 + i) for i, (key, payload) in enumerate(_stream() + tail)]
    single, bulk = _table(), _table()
    for sample in stream:
        single.on_sample(*sample)
    for i in range(0, len(stream), cut):
        bulk.on_samples(stream[i : i + cut])
    assert bulk.received == 18 and bulk.drops.total() == 5
    assert bulk.link_report()["reordered"] == [2, 0]  # kuramoto/2's two late ones; kuramoto/3's came in order
    _same_table(bulk, single)


def test_links_with_as_many_delays_share_one_percentile_call_with_numpys_figures_per_link() -> None:
    from gridswarm.runtime.links import LinkStats, percentiles

    rng = np.random.default_rng(4)
    links = [LinkStats() for _ in range(7)]
    for link, count in zip(links, (0, 1, 300, 300, 2048, 5000, 5001), strict=True):  # empty, partial, wrapped rings
        for seq in range(count):
            link.observe(seq, float(rng.exponential(2.0)))
    got = percentiles(links)
    for link, (p50, p99, worst) in zip(links[1:], got[1:], strict=True):
        d = link.kept()
        assert d.size == min(link.n_delays, 2048)
        assert (p50, p99, worst) == (*np.percentile(d, [50, 99]).tolist(), float(d.max()))  # to the last bit
    assert got[0] == (0.0, 0.0, 0.0) and links[3].percentiles() == got[3]
    links[2].observe(300, 99.0)  # a new delay: that link alone is computed again
    assert percentiles(links)[2][2] == 99.0 and percentiles(links)[3] == got[3]
