"""The coordinator's intake, in-process: states in as a Zenoh callback hands them over (key, payload, MAC), the
barrier over them, and batches taken only from the process plan's batching shard hosts."""

from __future__ import annotations

import numpy as np
import pytest

from gridswarm.agents.kuramoto import STATE
from gridswarm.batch import batch_body, batch_type
from gridswarm.coordinator.utility.intake import Intake
from gridswarm.names import key
from gridswarm.plan import ProcessPlan
from gridswarm.security.auth import Credentials
from gridswarm.wire import encode

RUN = "unit"
IDS = [f"kuramoto/{i}" for i in range(1, 7)]


def state(agent: str, seq: int, phase: float = 1.0, src: str | None = None) -> tuple[str, bytes, None]:
    body = {"phase": phase, "omega": 0.5}
    return key(RUN, agent, "state"), encode(STATE.name, src or agent, seq, seq * 0.01, body), None


def batch(leader: str, ids: list[str], seq: int, phase: float = 2.0) -> tuple[str, bytes, None]:
    fields = {"phase": np.full(len(ids), phase), "omega": np.zeros(len(ids))}
    return key(RUN, leader, "state"), encode(batch_type(STATE).name, leader, seq, 0.0, batch_body(ids, fields)), None


class Woken:
    def __init__(self) -> None:
        self.count = 0

    def __call__(self) -> None:
        self.count += 1


def intake(batches: dict | None = None, credentials: Credentials | None = None) -> tuple[Intake, Woken]:
    woken = Woken()
    return Intake(IDS, {"state": STATE}, batches or {}, credentials, woken), woken


def test_newer_states_are_taken_duplicates_and_replays_counted() -> None:
    got, _ = intake()
    got.on_state(*state("kuramoto/2", 3, phase=0.3))
    got.on_state(*state("kuramoto/2", 3, phase=0.9))  # the same step again
    got.on_state(*state("kuramoto/2", 1, phase=0.9))  # an older one
    got.on_state(*state("kuramoto/2", 4, phase=0.4))
    assert got.latest()["state"]["phase"][1] == 0.4 and got.latest()["state"]["omega"][1] == 0.5
    assert got.seq_range(np.array([1])) == (4, 4)
    assert got.dropped() == {"duplicate": 1, "replay": 1}


def test_unknown_sources_forged_senders_and_bad_macs_are_counted_not_taken() -> None:
    creds = Credentials.generate(IDS)
    got, _ = intake(credentials=creds)
    k, payload, _ = state("kuramoto/9", 1)
    got.on_state(k, payload, creds.sign("kuramoto/1", payload))  # no agent of this run
    k, payload, _ = state("kuramoto/1", 1, src="kuramoto/2")
    got.on_state(k, payload, creds.sign("kuramoto/1", payload))  # kuramoto/1 speaking for kuramoto/2
    k, payload, _ = state("kuramoto/1", 1)
    got.on_state(k, payload, creds.sign("kuramoto/2", payload))  # signed by another
    got.on_state(k, payload, None)
    assert got.dropped() == {"unknown_source": 1, "src_mismatch": 1, "bad_mac": 2}
    got.on_state(k, payload, creds.sign("kuramoto/1", payload))
    assert got.seq_range(np.array([0])) == (1, 1) and got.dropped()["bad_mac"] == 2


def test_batches_are_taken_only_from_the_plans_batching_shard_hosts() -> None:
    """kuramoto/1–2 come from a bridge; the rest are shard hosts of two that batch."""
    plan = ProcessPlan.from_ids(IDS, 2, bridges=[IDS[:2]], batch=True)
    assert plan.batches() == {"kuramoto/3": ("kuramoto/3", "kuramoto/4"), "kuramoto/5": ("kuramoto/5", "kuramoto/6")}
    got, _ = intake(plan.batches())
    got.on_state(*batch("kuramoto/3", ["kuramoto/3", "kuramoto/4"], 1, phase=2.5))
    assert got.latest()["state"]["phase"][2:4].tolist() == [2.5, 2.5] and got.dropped() == {}
    got.on_state(*batch("kuramoto/1", ["kuramoto/1", "kuramoto/2"], 1))  # a bridge publishes per agent
    got.on_state(*batch("kuramoto/4", ["kuramoto/3", "kuramoto/4"], 2))  # not the shard's key
    got.on_state(*batch("kuramoto/5", ["kuramoto/5", "kuramoto/1"], 1))  # speaks for an agent not its own
    assert got.dropped() == {"src_mismatch": 3}
    assert got.seq_range(np.array([0, 1, 4, 5])) == (-1, -1)
    got.on_state(*batch("kuramoto/3", ["kuramoto/3", "kuramoto/4"], 1))  # the same batch again
    assert got.dropped()["duplicate"] == 2  # one per agent it carries


def test_the_barrier_wakes_once_when_the_last_state_of_step_k_arrives() -> None:
    plan = ProcessPlan.from_ids(IDS, 2, batch=True)
    got, woken = intake(plan.batches())
    got.expect(1)
    got.on_state(*batch("kuramoto/1", IDS[:2], 1))
    got.on_state(*batch("kuramoto/3", IDS[2:4], 1))
    assert not got.complete() and woken.count == 0 and got.late() == IDS[4:]
    got.on_state(*batch("kuramoto/5", IDS[4:], 0))  # a step behind: still awaited
    got.on_state(*batch("kuramoto/5", IDS[4:], 1))
    assert got.complete() and woken.count == 1 and got.late() == []
    got.on_state(*batch("kuramoto/5", IDS[4:], 1))  # a duplicate wakes nobody
    assert woken.count == 1


def test_lost_agents_are_not_waited_for() -> None:
    got, woken = intake()
    got.expect(1)
    got.excuse(["kuramoto/6", "recorder/0"])  # the recorder is no agent: ignored
    for a in IDS[:5]:
        got.on_state(*state(a, 1))
    assert got.complete() and woken.count == 1
    got.expect(2)
    for a in IDS[:4]:
        got.on_state(*state(a, 2))
    assert not got.complete() and got.late() == ["kuramoto/5"]
    got.excuse(["kuramoto/5", "kuramoto/6"])  # lost while the barrier waits: it is complete now
    assert got.complete() and woken.count == 1  # the driver, which excuses, checks for itself
    got.excuse([])  # both back: awaited again
    assert got.late() == ["kuramoto/5", "kuramoto/6"] and not got.complete()
    got.on_state(*state("kuramoto/5", 2))
    got.on_state(*state("kuramoto/6", 2))
    assert got.complete() and woken.count == 2
    got.expect(3)
    got.excuse(["kuramoto/6"])
    for a in [*IDS[:4], "kuramoto/6"]:  # an excused agent's state still comes: it stands in for nobody
        got.on_state(*state(a, 3))
    assert not got.complete() and got.late() == ["kuramoto/5"]


def test_the_board_carries_the_latest_coupled_values_and_their_steps() -> None:
    from gridswarm.state_board import parse_entry

    got, _ = intake()
    got.on_state(*state("kuramoto/4", 7, phase=0.7))
    seq, _, values = parse_entry(got.board({"state": ("phase",)})["state"], len(IDS), ["phase"])
    assert seq.tolist() == [-1, -1, -1, 7, -1, -1] and values["phase"][3] == 0.7
    assert set(got.board({"state": ("phase",)})["state"]["values"]) == {"phase"}


@pytest.mark.parametrize(("type_", "body", "reason"), [
    (STATE.name, {"phase": 7.0, "omega": 0.0}, "out_of_range"),
    (STATE.name, {"phase": 1.0}, "bad_body"),
    (STATE.name, {"phase": "x", "omega": 0.0}, "bad_body"),
    ("agent.status", {"state": "done", "pid": 1, "host": "h", "published": 0, "received": 0, "dropped": {},
                      "overruns": 0, "steps": 0}, "unknown_type"),  # a message type, but no channel's
    ("kuramoto.nothing", {"phase": 1.0, "omega": 0.0}, "unknown_type"),
])
def test_a_malformed_state_is_counted(type_: str, body: dict, reason: str) -> None:
    import gridswarm.messages  # noqa: F401  (registers agent.status)

    got, _ = intake()
    got.on_state(key(RUN, "kuramoto/1", "state"), encode(type_, "kuramoto/1", 1, 0.0, body), None)
    assert got.dropped() == {reason: 1} and got.seq_range(np.array([0])) == (-1, -1)


def test_unsigned_a_forged_seq_far_ahead_moves_nothing() -> None:
    """In real time the seq window holds; in lockstep no genuine state is ahead of the step the barrier awaits."""
    got, _ = intake()
    got.on_state(*state("kuramoto/2", 0, phase=0.1))
    got.on_state(*state("kuramoto/2", 10**6, phase=3.0))
    got.on_state(*state("kuramoto/2", 1, phase=0.2))
    assert got.latest()["state"]["phase"][1] == 0.2 and got.dropped() == {"seq_jump": 1}
    got.expect(2)
    got.on_state(*state("kuramoto/3", 3, phase=3.0))  # inside the window, but no agent has tick 3 yet
    assert got.dropped() == {"seq_jump": 2} and "kuramoto/3" in got.late()
    assert got.taken()["kuramoto/2"] == (2, 1)


def test_a_burst_taken_at_once_counts_and_orders_as_one_state_at_a_time() -> None:
    """Samples queue where they arrive and are taken in together by the first reader: an agent's two states of
    one burst apply in order, bad ones are counted, the barrier is woken once when the queue could complete it."""
    got, woken = intake()
    got.expect(1)
    got.on_state(*state("kuramoto/1", 1, phase=0.1))
    got.on_state(*state("kuramoto/1", 2, phase=0.2))  # ahead of the barrier: a seq jump
    got.on_state(*state("kuramoto/2", 0, phase=0.3))
    got.on_state(*state("kuramoto/2", 1, phase=0.4))  # the same agent later in the burst: taken after its step 0
    got.on_state(key(RUN, "kuramoto/3", "state"), b"\xc1garbage", None)
    got.on_state(*state("kuramoto/9", 1))  # no agent of this run
    assert woken.count == 1  # six samples queued for six awaited states
    assert not got.complete() and got.late() == IDS[2:]
    assert got.latest()["state"]["phase"][:2].tolist() == [0.1, 0.4]
    assert got.dropped() == {"seq_jump": 1, "malformed": 1, "unknown_source": 1}
    for a in IDS[2:]:
        got.on_state(*state(a, 1))
    assert got.complete() and woken.count == 2 and got.taken()["kuramoto/2"] == (2, 1)


def test_a_queue_nobody_reads_is_taken_in_where_it_fills() -> None:
    """Real time between the driver's looks: the sample that fills the queue takes it in on its own thread (with
    the states of one agent in order, and the completed barrier woken — nobody else announced it)."""
    got, woken = intake()
    got.expect(1)
    got.excuse(IDS[1:])
    for _ in range(4 * len(IDS) + 256):  # one awaited state, then repeats: the wake-up came with the first
        got.on_state(*state("kuramoto/1", 1))
    assert woken.count == 1
    got.expect(2)
    got.on_state(*state("kuramoto/1", 2))
    assert woken.count == 2 and got.dropped() == {"duplicate": 4 * len(IDS) + 255}


def test_genuine_unsigned_states_skip_the_envelope_and_the_rest_still_takes_it(monkeypatch) -> None:
    """The compiled struct path is what every unsigned state takes (else it would be dead code); a state it
    refuses — another agent's src on this key — still reaches the full path, which counts it."""
    got, _ = intake()
    full: list[str] = []
    decoded = Intake.decoded
    monkeypatch.setattr(Intake, "decoded", lambda self, k, *a, **kw: full.append(k) or decoded(self, k, *a, **kw))
    got.on_state(*state("kuramoto/1", 2, phase=0.7))
    got.on_state(*state("kuramoto/3", 2, src="kuramoto/4"))
    assert got.latest()["state"]["phase"][0] == 0.7 and full == [key(RUN, "kuramoto/3", "state")]
    assert got.dropped() == {"src_mismatch": 1}
