"""Bad input thrown at running agents: malformed msgpack, wrong types, NaN, an unknown source, an oversize
payload. The agents keep stepping and summary.json counts each by reason."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import msgpack
import pytest
import zenoh

from gridswarm.bus import open_session
from gridswarm.coordinator.launch.launcher import launch, resolve
from gridswarm.names import key
from gridswarm.participants import Presence
from gridswarm.wire import encode

pytestmark = pytest.mark.timeout(120)
COPIES = 3


def _bad_messages(run: str) -> list[tuple[str, bytes]]:
    target = key(run, "kuramoto/2", "state")
    good = {"phase": 1.0, "omega": 1.0}
    return [
        (target, b"\xc1\xc1 not msgpack"),  # malformed
        (target, encode("kuramoto.state", "kuramoto/2", 10**6, 0.0, {"phase": "one", "omega": 1.0})),  # bad_body
        (target, encode("kuramoto.state", "kuramoto/2", 10**6 + 1, 0.0, {"phase": math.nan, "omega": 1.0})),
        (key(run, "kuramoto/99", "state"), encode("kuramoto.state", "kuramoto/99", 1, 0.0, good)),  # unknown
        (target, msgpack.packb({"v": 1, "pad": b"x" * 100_000})),  # oversize
    ]


def test_agents_survive_and_count_bad_input(tmp_path: Path, kuramoto: Path) -> None:
    scenario = resolve(kuramoto, "realtime", ["kuramoto.n=4", "run.duration=4", "timeline=[]"])
    run = scenario.run.name
    result: dict = {}
    launcher = threading.Thread(target=lambda: result.update(launch(scenario, tmp_path)), daemon=True)
    launcher.start()
    with open_session(scenario.bus) as session:
        alive = Presence(session, run, ["kuramoto/1", "kuramoto/2", "kuramoto/3", "kuramoto/4"])
        try:
            alive.wait_all(30, "test waiting for agents")
            time.sleep(1.0)  # into the stepping
            for _ in range(COPIES):
                for k, payload in _bad_messages(run):
                    session.put(k, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        finally:
            alive.close()
        launcher.join(90)
    assert not launcher.is_alive() and result, "the run did not finish"
    steps = scenario.run.steps
    for agent in result["agents"]:
        assert agent["state"] == "done" and agent["steps"] == steps, agent
        dropped = agent["dropped"]
        for reason in ("malformed", "bad_body", "non_finite", "unknown_source", "oversize"):
            assert dropped.get(reason) == COPIES, (agent["id"], reason, dropped)
