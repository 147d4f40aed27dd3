"""Real time's intake (`gridswarm.runtime.intake`): states queued by Zenoh, read once per step, each still stamped
with its arrival — and, end to end, a real-time run whose link delays are the network's, not the wait for a step.

The sending side is plain zenoh-python and msgpack in another OS process; the recording is read with the
official mcap reader.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import msgpack
import pytest
import zenoh
from mcap.reader import make_reader
from support import SCENARIOS, gridswarm

from gridswarm.bus import free_tcp_endpoint
from gridswarm.family import family
from gridswarm.runtime.intake import STEPS_QUEUED, Intake
from gridswarm.runtime.neighbours import NeighbourTable

pytestmark = pytest.mark.timeout(120)

RUN = "intake"
HOLD_S = 0.3  # how long the states sit in the queue before the test reads it

# Per line "COUNT" on stdin, publishes the next COUNT kuramoto states of agent 2 (seqs from 0 on), stamped or not,
# and says "sent"; ends at "stop".
SENDER = textwrap.dedent("""
    import json, sys, time
    import msgpack, zenoh
    endpoint, stamped = sys.argv[1], sys.argv[2] == "stamped"
    conf = zenoh.Config()
    for path, value in {"mode": "peer", "connect/endpoints": [endpoint], "scouting/multicast/enabled": False}.items():
        conf.insert_json5(path, json.dumps(value))
    session = zenoh.open(conf)
    key = "gs/intake/kuramoto/2/state"
    pub = session.declare_publisher(key)
    while not pub.matching_status.matching:
        time.sleep(0.01)
    stamp = zenoh.TimestampInstrumentationBuilder().set_receive(True).build() if stamped else None
    seq = 0
    for line in sys.stdin:
        if line.strip() == "stop":
            break
        for seq in range(seq, seq + int(line)):
            state = {"v": 1, "type": "kuramoto.state", "src": "kuramoto/2", "seq": seq, "t_sim": seq * 0.01,
                     "t_pub": time.time_ns(), "body": {"phase": 0.1 * seq, "omega": 1.0}}
            pub.put(msgpack.packb(state), timestamp_instrumentation=stamp)
        seq += 1
        print("sent", flush=True)
""")


def _table() -> NeighbourTable:
    family("kuramoto")  # registers its message types, as an agent's process does
    return NeighbourTable(["kuramoto/1", "kuramoto/2"], [1], ["phase"], "kuramoto.state", "state")


def _sender(endpoint: str, stamped: bool) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", SENDER, endpoint, "stamped" if stamped else "plain"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)


def _send(sender: subprocess.Popen[str], count: int) -> None:
    assert sender.stdin is not None and sender.stdout is not None
    sender.stdin.write(f"{count}\n")
    assert sender.stdout.readline().strip() == "sent"


@pytest.fixture
def listening() -> tuple[zenoh.Session, str]:
    endpoint = free_tcp_endpoint()
    conf = zenoh.Config()
    for path, value in {"mode": "peer", "listen/endpoints": [endpoint], "scouting/multicast/enabled": False}.items():
        conf.insert_json5(path, json.dumps(value))
    session = zenoh.open(conf)
    yield session, endpoint
    session.close()


@pytest.mark.parametrize("stamped", [True, False])
def test_a_queued_state_keeps_its_arrival_time_when_its_sender_asks_for_it(listening, stamped: bool) -> None:
    session, endpoint = listening
    table = _table()
    intake = Intake(session, f"gs/{RUN}/kuramoto/*/state", table, senders=2, allowed_origin=zenoh.Locality.REMOTE)
    sender = _sender(endpoint, stamped)
    try:
        _send(sender, 5)
        time.sleep(HOLD_S)
        assert intake.drain() == 5
    finally:
        sender.communicate("stop\n", timeout=10)
        intake.undeclare()
    link = table.link_report()
    assert not table.drops.by_source, table.drops.by_source
    assert link["src"] == ["kuramoto/2"] and link["received"] == [5] and link["lost"] == [0]
    if stamped:  # Zenoh's receive stamp: the delay is the loopback's, far below the time spent queued
        assert 0 < link["delay_max_ms"][0] < 0.5 * HOLD_S * 1e3, link
    else:  # no stamp asked for: stamped when read, so the wait in the queue counts
        assert link["delay_p50_ms"][0] >= HOLD_S * 1e3, link
    values, mask = table.latest()
    assert mask.tolist() == [[False, True]] and values["phase"][0, 1] == pytest.approx(0.4)


def test_a_queue_that_overflows_is_counted_and_its_losses_show(listening) -> None:
    session, endpoint = listening
    table = _table()
    logged: list[str] = []
    intake = Intake(session, f"gs/{RUN}/kuramoto/*/state", table, senders=1, allowed_origin=zenoh.Locality.REMOTE,
                    log=logged.append)
    sender = _sender(endpoint, stamped=True)
    try:
        _send(sender, 1)  # seq 0, read at once: the link's count starts there
        time.sleep(HOLD_S)
        assert intake.drain() == 1 and intake.full == 0
        _send(sender, 3 * STEPS_QUEUED)  # seqs 1…48 while nobody reads
        time.sleep(HOLD_S)
        assert intake.drain() == STEPS_QUEUED  # the ring keeps the newest
    finally:
        sender.communicate("stop\n", timeout=10)
        intake.undeclare()
    assert intake.full == 1 and len(logged) == 1 and "full" in logged[0]
    assert table.latest()[0]["phase"][0, 1] == pytest.approx(0.1 * 3 * STEPS_QUEUED)  # the newest state won
    link = table.link_report()
    assert link["received"] == [1 + STEPS_QUEUED] and link["lost"] == [2 * STEPS_QUEUED]  # as if the network's


def test_real_time_link_delays_are_the_networks_not_the_wait_for_the_next_step(tmp_path: Path) -> None:
    """At dt = 0.1 s an agent reads its neighbours' states up to a step after they came; the recorded link delays
    must still be the loopback's milliseconds, as Zenoh stamped them on arrival."""
    out = tmp_path / "rt"
    gridswarm("run", str(SCENARIOS / "kuramoto.toml"), "--mode", "realtime", "--out", str(out), "--set", "kuramoto.n=3",
              "--set", "run.dt=0.1", "--set", "run.duration=2.0")
    p50: list[float] = []
    with (out / "run.mcap").open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            if channel.topic.endswith("/links"):
                p50 += msgpack.unpackb(message.data)["body"]["delay_p50_ms"]
    assert len(p50) >= 6  # every agent's links at the end, from both neighbours
    assert 0 < max(p50) < 25, p50  # stamped when read it would be ≈ 100 ms, the step
    summary = json.loads((out / "summary.json").read_text())
    assert all(a["intake_full"] == 0 for a in summary["agents"])
    # each process's CPU while it stepped (≈ 0.03 s here), not its set-up: 3 agents asleep most of 2 s
    assert all(0 < a["cpu_s"] < 0.25 for a in summary["agents"]), summary["agents"]  # importing alone is ≈ 0.5 s
    assert 0 < summary["coordinator"]["cpu_s"] < summary["duration_s"]
