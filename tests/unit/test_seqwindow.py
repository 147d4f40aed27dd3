"""The seq window: replays caught; unsigned, one forged seq far ahead moves nothing, two consistent ones move it."""

from __future__ import annotations

import pytest

from gridswarm.agents.kuramoto import STATE
from gridswarm.runtime.neighbours import NeighbourTable
from gridswarm.security.seqwindow import REPLAY_WINDOW, Seq, SeqWindow
from gridswarm.wire import Drop, encode

pytestmark = pytest.mark.timeout(30)
IDS = ["kuramoto/1", "kuramoto/2"]


def _verdicts(window: SeqWindow, seqs: list[int]) -> list[str]:
    return [str(window.admit("a", s)) for s in seqs]


def test_signed_the_newest_seq_rules_and_older_than_the_window_is_a_replay() -> None:
    w = SeqWindow(signed=True)
    assert _verdicts(w, [0, 1, 10**6, 5]) == ["take", "take", "take", "replay"]
    assert w.newest("a") == 10**6


def test_unsigned_one_seq_far_ahead_is_a_jump_and_the_stream_goes_on() -> None:
    w = SeqWindow(signed=False)
    assert _verdicts(w, [0, 1, 2, 10**6, 3, 4]) == ["take", "take", "take", "seq_jump", "take", "take"]
    assert w.newest("a") == 4
    # inside the window, one message moves it at most REPLAY_WINDOW ahead: the genuine next seq still counts
    assert _verdicts(w, [4 + REPLAY_WINDOW, 5, 4 + 2 * REPLAY_WINDOW + 1]) == ["take", "take", "seq_jump"]


def test_unsigned_the_window_moves_with_two_consistent_seqs_either_way() -> None:
    w = SeqWindow(signed=False)
    assert _verdicts(w, [0, 1, 500, 501, 502]) == ["take", "take", "seq_jump", "restart", "take"]  # back after a gap
    assert _verdicts(w, [10, 11, 12]) == ["replay", "restart", "take"]  # a stream started again further back
    assert _verdicts(w, [10**6, 10**6, 13]) == ["seq_jump", "seq_jump", "take"]  # the same seq twice is no stream


def test_unsigned_a_first_seq_far_ahead_does_not_anchor_the_window() -> None:
    w = SeqWindow(signed=False)
    assert _verdicts(w, [10**6, 0, 1]) == ["seq_jump", "take", "take"]
    w.anchor(["b"], 700)  # a resumed receiver joins at step 700
    assert [str(w.admit("b", s)) for s in (701, 702)] == ["take", "take"]


def test_the_lockstep_horizon_refuses_a_seq_no_genuine_sender_has_reached() -> None:
    w = SeqWindow(signed=False)
    assert w.admit("a", 0, horizon=3) is Seq.TAKE and w.admit("a", 4, horizon=3) is Drop.SEQ_JUMP


def _state(agent: str, seq: int, phase: float) -> bytes:
    return encode(STATE.name, agent, seq, 0.01 * seq, {"phase": phase, "omega": 1.0})


def test_a_neighbour_table_keeps_using_the_genuine_states_after_a_forged_jump() -> None:
    t = NeighbourTable(IDS, [1], ["phase"], STATE.name, "state")
    key = "gs/r/kuramoto/2/state"
    for seq in range(3):
        t.on_sample(key, _state("kuramoto/2", seq, 1.0 + seq))
    t.on_sample(key, _state("kuramoto/2", 10**6, 6.0))
    for seq in range(3, 6):
        t.on_sample(key, _state("kuramoto/2", seq, 1.0 + seq))
    u, _ = t.inputs_at(5, timeout_s=0.1)
    assert u["phase"][0, 1] == 6.0 and t.latest()[0]["phase"][0, 1] == 6.0  # seq 5's value, not the forgery's
    assert t.drops.by_reason() == {"seq_jump": 1}
