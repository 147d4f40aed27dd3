"""Message authentication: agents sign with their run keys; unsigned, wrongly signed and replayed messages are
rejected and counted, and the run goes on."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
import zenoh

from gridswarm.bus import open_session
from gridswarm.coordinator.launch.launcher import launch, resolve, with_new_credentials
from gridswarm.names import key
from gridswarm.participants import Presence
from gridswarm.security.auth import Credentials, sign, verify
from gridswarm.wire import encode

pytestmark = pytest.mark.timeout(120)


def test_sign_and_verify() -> None:
    k = b"k" * 32
    mac = sign(k, b"payload")
    assert verify(k, b"payload", mac) and not verify(k, b"payload!", mac) and not verify(b"x" * 32, b"payload", mac)
    assert not verify(k, b"payload", None)


def test_forged_unsigned_and_replayed_messages_are_rejected(tmp_path: Path, kuramoto: Path) -> None:
    scenario = resolve(kuramoto, "realtime", ["kuramoto.n=3", "run.duration=4", "timeline=[]", "security.hmac=true"])
    scenario = with_new_credentials(scenario, tmp_path / "credentials.json")
    run = scenario.run.name
    target = key(run, "kuramoto/2", "state")
    captured: list[tuple[bytes, bytes]] = []
    result: dict = {}
    with open_session(scenario.bus) as session:
        sub = session.declare_subscriber(target, lambda s: captured.append(
            (s.payload.to_bytes(), s.attachment.to_bytes() if s.attachment is not None else b"")))
        # a peer's states reach us only over a link to it, and its subscriptions travelled ahead of them on that
        # link: once both receivers are heard, our puts reach them (a liveliness token may come sooner, by way of
        # another peer)
        heard = {a: threading.Event() for a in ("kuramoto/1", "kuramoto/3")}
        links = [session.declare_subscriber(key(run, a, "state"), lambda _s, e=e: e.set()) for a, e in heard.items()]
        alive = Presence(session, run, ["kuramoto/1", "kuramoto/2", "kuramoto/3"])
        launcher = threading.Thread(target=lambda: result.update(launch(scenario, tmp_path)), daemon=True)
        launcher.start()
        try:
            alive.wait_all(30, "test waiting for agents")
            assert all(e.wait(30) for e in heard.values()), "the receivers were never heard"
            time.sleep(2.0)  # well past step 64, so the first steps are replays now
            forged = encode("kuramoto.state", "kuramoto/2", 10**6, 0.0, {"phase": 3.0, "omega": 1.0})
            old = captured[:3]
            assert len(old) == 3 and all(verify(Credentials.load(tmp_path / "credentials.json").key("kuramoto/2"),
                                                p, m) for p, m in old)
            for payload, mac in [(forged, None), (forged, b"\0" * 16), *old]:
                session.put(target, payload, attachment=mac, congestion_control=zenoh.CongestionControl.BLOCK)
        finally:
            alive.close()
            for entity in (sub, *links):
                entity.undeclare()
        launcher.join(90)
    assert result, "the run did not finish"
    for agent in result["agents"]:
        assert agent["state"] == "done" and agent["steps"] == scenario.run.steps
        if agent["id"] != "kuramoto/2":
            assert agent["dropped"].get("bad_mac") == 2 and agent["dropped"].get("replay") == 3, agent["dropped"]
