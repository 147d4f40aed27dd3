"""Random bytes published on every key of a running swarm — agent states, links, statuses, every coordinator
channel: every agent finishes, the coordinator too, and each drop is counted."""

from __future__ import annotations

import os
import socket
import threading
import time
from pathlib import Path

import pytest
import zenoh

from gridswarm.bus import open_session
from gridswarm.coordinator.launch.launcher import launch, resolve
from gridswarm.names import coord_key, key
from gridswarm.participants import Presence

pytestmark = pytest.mark.timeout(120)
AGENTS = ["kuramoto/1", "kuramoto/2", "kuramoto/3"]
ROUNDS = 20


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_random_bytes_on_every_key(tmp_path: Path, kuramoto: Path, mode: str) -> None:
    duration = 20 if mode == "lockstep" else 3  # lockstep runs faster than real time: leave time to inject
    scenario = resolve(kuramoto, mode, ["kuramoto.n=3", f"run.duration={duration}", "timeline=[]"])
    run = scenario.run.name
    keys = [key(run, a, ch) for a in AGENTS for ch in ("state", "links", "status")]
    keys += [coord_key(run, ch) for ch in ("run", "tick", "ref", "event", "status")]
    result: dict = {}
    launcher = threading.Thread(target=lambda: result.update(launch(scenario, tmp_path)), daemon=True)
    launcher.start()
    host, _, port = scenario.bus.rendezvous.removeprefix("tcp/").rpartition(":")
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # join once the coordinator listens: no reconnect back-off to sit out
        try:
            socket.create_connection((host, int(port)), timeout=0.5).close()
            break
        except OSError:
            time.sleep(0.05)
    with open_session(scenario.bus) as session:
        alive = Presence(session, run, AGENTS)
        try:
            alive.wait_all(30, "test waiting for agents")
            time.sleep(0.3)
            for _ in range(ROUNDS):
                for k in keys:
                    session.put(k, os.urandom(1 + os.urandom(1)[0]), congestion_control=zenoh.CongestionControl.BLOCK)
        finally:
            alive.close()
        launcher.join(90)
    assert result and result["state"] == "done", result
    steps = scenario.run.steps
    for agent in result["agents"]:
        assert agent["state"] == "done" and agent["steps"] == steps
        # each agent hears the three state keys and the tick, ref, run and status channels of the coordinator
        assert sum(agent["dropped"].values()) >= ROUNDS * 3, agent["dropped"]
    assert sum(result["coordinator"]["dropped"].values()) >= ROUNDS * 3  # states and statuses it listens to
    assert result["recorder"]["missing"] == {}
