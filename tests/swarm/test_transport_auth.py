"""Transport security: every session logs in to the run's router, whose generated ACL lets each participant put
only on its own keys. A process without the run's credentials cannot join; an authenticated agent's put on
another agent's key reaches no one."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
import zenoh
from support import wait_port

from gridswarm.bus import BusError, open_session
from gridswarm.coordinator.launch.launcher import launch, resolve, with_new_credentials
from gridswarm.names import key
from gridswarm.participants import Presence
from gridswarm.security.auth import VIEWER, Credentials
from gridswarm.wire import encode

pytestmark = pytest.mark.timeout(120)
AGENTS = ["kuramoto/1", "kuramoto/2", "kuramoto/3"]
SPOOF_SEQ = 10**6



def test_logins_and_access_control(tmp_path: Path, kuramoto: Path) -> None:
    scenario = resolve(kuramoto, "realtime", ["kuramoto.n=3", "run.duration=4", "security.transport=usrpwd"])
    scenario = with_new_credentials(scenario, tmp_path / "credentials.json")
    assert scenario.bus.mode == "client"
    creds = Credentials.load(tmp_path / "credentials.json")
    run = scenario.run.name
    result: dict = {}
    launcher = threading.Thread(target=lambda: result.update(launch(scenario, tmp_path)), daemon=True)
    launcher.start()
    wait_port(scenario.bus.rendezvous)
    for login in (None, ("kuramoto/1", "not the password"), ("intruder", "x")):
        with pytest.raises(BusError), open_session(scenario.bus, login=login):
            pass
    seen: list[int] = []
    observer_login = (VIEWER, creds.passwords[VIEWER])
    with (open_session(scenario.bus, login=observer_login) as observer,
          open_session(scenario.bus, login=observer_login) as read_only,
          open_session(scenario.bus, login=("kuramoto/1", creds.passwords["kuramoto/1"])) as agent_1):
        victim = key(run, "kuramoto/2", "state")
        sub = observer.declare_subscriber(victim, lambda s: seen.append(_seq(s.payload.to_bytes())))
        alive = Presence(observer, run, AGENTS)
        try:
            alive.wait_all(30, "observer waiting for agents")
            time.sleep(1.0)
            spoof = encode("kuramoto.state", "kuramoto/2", SPOOF_SEQ, 0.0, {"phase": 3.0, "omega": 1.0})
            for _ in range(5):
                agent_1.put(victim, spoof, congestion_control=zenoh.CongestionControl.BLOCK)
                read_only.put(victim, spoof, congestion_control=zenoh.CongestionControl.BLOCK)  # observers cannot put
            time.sleep(0.5)
        finally:
            alive.close()
            sub.undeclare()
        launcher.join(90)
    assert result and result["state"] == "done", result
    assert len(seen) > 50 and SPOOF_SEQ not in seen  # the genuine messages arrive; the spoofed ones never do
    for agent in result["agents"]:
        assert agent["state"] == "done" and agent["dropped"] == {}, agent


def _seq(payload: bytes) -> int:
    import msgpack

    return int(msgpack.unpackb(payload)["seq"])
