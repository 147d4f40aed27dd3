"""Liveliness per process: a shard host holds one alive and one ready token for all its agents, read here with
plain zenoh-python; SIGKILL of the host makes the coordinator count every agent it carried lost."""

from __future__ import annotations

import json
import signal
import time
import tomllib
from pathlib import Path

import pytest
import zenoh
from support import start_run, summary, wait_for_agents, wait_stepping

pytestmark = pytest.mark.timeout(120)

HOSTS = (("kuramoto/1", "kuramoto/2", "kuramoto/3"), ("kuramoto/4", "kuramoto/5", "kuramoto/6"))


def bus_session(out: Path) -> tuple[zenoh.Session, str]:
    """A plain peer session on the run's rendezvous, from the run's own scenario.toml; and the run id."""
    scenario = tomllib.loads((out / "scenario.toml").read_text())
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("connect/endpoints", json.dumps([scenario["bus"]["rendezvous"]]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf), scenario["run"]["name"]


def tokens(session: zenoh.Session, prefix: str, want: set[str], timeout_s: float = 10) -> set[str]:
    """The keys of the liveliness tokens under ``prefix``, asked until they include ``want`` (peers' tokens reach
    a new session as it links to them) or ``timeout_s`` passed."""
    deadline = time.monotonic() + timeout_s
    while True:
        found = {str(r.ok.key_expr) for r in session.liveliness().get(f"{prefix}/**", timeout=2.0) if r.ok}
        if want <= found or time.monotonic() > deadline:
            return found
        time.sleep(0.2)


def test_a_shard_host_holds_one_token_pair_and_its_loss_is_all_its_agents(tmp_path: Path, kuramoto: Path) -> None:
    out = tmp_path / "run"
    proc = start_run(out, kuramoto, "kuramoto.n=6", "launch.agents_per_process=3", "launch.batch=true",
                     "run.duration=20", "faults.on_agent_lost=continue")
    hosts = wait_for_agents(out, len(HOSTS))
    wait_stepping(out)
    session, run = bus_session(out)
    with session:
        for kind in ("alive", "ready"):
            want = {f"gs/{run}/{kind}/{who}" for who in (HOSTS[0][0], HOSTS[1][0], "coord/0", "recorder/0")}
            assert tokens(session, f"gs/{run}/{kind}", want) == want  # none for kuramoto/2, /3, /5, /6
    victim = next(p for p in hosts if HOSTS[1][0] in p.cmdline())
    victim.send_signal(signal.SIGKILL)
    _, err = proc.communicate(timeout=90)
    assert proc.returncode == 0, err
    s = summary(out)
    assert sorted(lost["id"] for lost in s["lost"]) == list(HOSTS[1])
    states = {a["id"]: a["state"] for a in s["agents"]}
    assert {a: states[a] for a in HOSTS[0]} == dict.fromkeys(HOSTS[0], "done")
    assert {a: states[a] for a in HOSTS[1]} == dict.fromkeys(HOSTS[1], "lost")
