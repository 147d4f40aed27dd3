"""TLS transport: a run over mutual TLS with a per-run CA completes; a plain-tcp session, one without a client
certificate and one whose certificate another CA signed are refused; a session holding one participant's login
but another's certificate may connect and yet put nothing (the ACL wants both)."""

from __future__ import annotations

import stat
import threading
import time
from pathlib import Path

import msgpack
import pytest
import zenoh
from support import wait_port

from gridswarm.bus import BusError, Login, open_session, zenoh_config
from gridswarm.coordinator.launch.launcher import launch, resolve, with_new_credentials
from gridswarm.names import key
from gridswarm.participants import Presence
from gridswarm.security.auth import VIEWER, Credentials, transport_login
from gridswarm.security.tls import TlsError, issue, settings, tls_folder
from gridswarm.wire import encode

pytestmark = pytest.mark.timeout(120)
AGENTS = ["kuramoto/1", "kuramoto/2", "kuramoto/3", "kuramoto/4"]
SPOOF_SEQ = 10**6



def test_certificates_and_settings(tmp_path: Path) -> None:
    issue(tmp_path, ["kuramoto/1"], ["127.0.0.1"])
    assert {p.name for p in tmp_path.iterdir()} == {"ca.pem", "router.pem", "router.key", "kuramoto-1.pem",
                                                    "kuramoto-1.key"}
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in tmp_path.glob("*.key"))
    client = settings(tmp_path, "kuramoto/1")
    assert client["enable_mtls"] and client["verify_name_on_connect"]
    assert "listen_certificate" in settings(tmp_path, "router")
    with pytest.raises(TlsError, match=r"no .*kuramoto-2\.pem"):
        settings(tmp_path, "kuramoto/2")


def test_a_run_over_tls_and_who_is_refused(tmp_path: Path, kuramoto: Path) -> None:
    scenario = resolve(kuramoto, "realtime", ["kuramoto.n=4", "run.duration=4", "security.transport=tls",
                                              "bus.mode=client"])
    scenario = with_new_credentials(scenario, tmp_path / "credentials.json")
    folder = tls_folder(tmp_path / "credentials.json")
    conf = zenoh_config(scenario.bus, "member", login=transport_login(scenario, "kuramoto/1"))
    assert '"tls/127.0.0.1:' in conf.get_json("connect/endpoints")
    creds = Credentials.load(tmp_path / "credentials.json")
    run = scenario.run.name
    issue(tmp_path / "other", ["kuramoto/1"], ["127.0.0.1"])  # a CA that is not the run's
    pw = creds.passwords["kuramoto/1"]
    refused = {
        "plain tcp": ("kuramoto/1", pw),
        "no client certificate": Login("kuramoto/1", pw, {"root_ca_certificate": str(folder / "ca.pem"),
                                                          "enable_mtls": True}),
        "certificate of another CA": Login("kuramoto/1", pw, {**settings(tmp_path / "other", "kuramoto/1"),
                                                              "root_ca_certificate": str(folder / "ca.pem")}),
    }
    result: dict = {}
    launcher = threading.Thread(target=lambda: result.update(launch(scenario, tmp_path)), daemon=True)
    launcher.start()
    wait_port(scenario.bus.rendezvous)
    for what, login in refused.items():
        with pytest.raises(BusError), open_session(scenario.bus, login=login):
            pytest.fail(f"a session with {what} joined the run")
    seen: list[int] = []
    mixed = Login("kuramoto/1", pw, settings(folder, VIEWER))  # a login with someone else's certificate
    with (open_session(scenario.bus, login=transport_login(scenario, VIEWER)) as observer,
          open_session(scenario.bus, login=mixed) as impostor,
          open_session(scenario.bus, login=transport_login(scenario, "kuramoto/1")) as agent_1):
        victim = key(run, "kuramoto/2", "state")
        sub = observer.declare_subscriber(victim, lambda s: seen.append(msgpack.unpackb(s.payload.to_bytes())["seq"]))
        alive = Presence(observer, run, AGENTS)
        try:
            alive.wait_all(30, "observer waiting for agents")
            time.sleep(0.5)
            spoof = encode("kuramoto.state", "kuramoto/2", SPOOF_SEQ, 0.0, {"phase": 3.0, "omega": 1.0})
            for _ in range(5):
                for session in (impostor, agent_1):  # neither may speak for kuramoto/2
                    session.put(victim, spoof, congestion_control=zenoh.CongestionControl.BLOCK)
            impostor.put(key(run, "kuramoto/1", "state"), spoof)  # nor may the impostor for "its own" agent
            launcher.join(90)  # the observer hears the run to its end
        finally:
            alive.close()
            sub.undeclare()
    assert result and result["state"] == "done", result
    assert len(seen) > 20 and SPOOF_SEQ not in seen, seen[-5:]  # genuine states arrive over TLS; spoofs never
    for agent in result["agents"]:
        assert agent["state"] == "done" and agent["dropped"] == {} and agent["received"] > 0, agent
    assert result["recorder"]["recorded"] > 100 and result["recorder"]["missing"] == {}
    assert "over TLS" in (tmp_path / "logs" / "router.log").read_text()
