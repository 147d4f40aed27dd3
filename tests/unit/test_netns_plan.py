"""The real-network plan (pure): scenario link rules → per-uplink sides, and what a real network refuses."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from gridswarm.config.scenario import scenario_from_dict
from gridswarm.coordinator.net.plan import NetPlanError, RealNetwork, plan

pytestmark = pytest.mark.timeout(30)


def _scenario(links: list[dict[str, Any]], n: int = 4, **extra: Any) -> Any:
    data = {"run": {"name": "plan", "family": "kuramoto", "dt": 0.01, "duration": 1.0, "mode": "realtime"},
            "bus": {"mode": "client", "rendezvous": "tcp/127.0.0.1:7500"},
            "kuramoto": {"n": n, "graph": "all"}, "net": {"links": links}}
    for table, values in extra.items():
        data.setdefault(table, {}).update(values)
    return scenario_from_dict(data)


def test_rules_about_every_destination_go_up_about_every_source_go_down() -> None:
    p = plan(_scenario([{"src": "kuramoto/1", "delay_s": 0.25, "jitter": "uniform", "jitter_s": 0.01},
                        {"src": "kuramoto/[23]", "loss": 0.1}]))
    up = {u.agents[0]: (u.up.rule, u.up.delay_s, u.up.loss) for u in p.uplinks}
    assert up == {"kuramoto/1": (0, 0.25, 0.0), "kuramoto/2": (1, 0.0, 0.1), "kuramoto/3": (1, 0.0, 0.1),
                  "kuramoto/4": (None, 0.0, 0.0)}
    assert all(u.down.rule is None for u in p.uplinks)
    down = plan(_scenario([{"dst": "kuramoto/4", "loss": 0.05}, {"delay_s": 0.01}]))
    assert [(u.up.rule, u.down.rule) for u in down.uplinks] == [(None, 1), (None, 1), (None, 1), (None, 0)]
    links = {link.name: link for link in p.relay_links()}
    first = p.uplink_of("kuramoto/1")
    assert links[first.ns].up.delay_s == 0.25 and links[first.ns].up.jitter == "uniform"
    assert links[first.ns].upstream == ("127.0.0.1", 7500) and links[first.ns].listen == (first.hub_addr, 7000)


def test_one_subnet_and_namespace_per_uplink() -> None:
    p = plan(_scenario([], n=6))
    assert len({u.ns for u in p.uplinks}) == 6 and all(u.ns.startswith(f"gs-{p.tag}-") for u in p.uplinks)
    addrs = [a for u in p.uplinks for a in (u.hub_addr, u.addr)]
    assert len(set(addrs)) == 12 and all(a.startswith("10.77.") for a in addrs)
    assert p.hub == f"gs-{p.tag}-hub" and len(p.namespaces) == 7


def test_a_shard_host_is_one_uplink_and_needs_one_rule() -> None:
    p = plan(_scenario([{"src": "kuramoto/[12]", "delay_s": 0.1}], launch={"agents_per_process": 2}))
    assert [u.agents for u in p.uplinks] == [("kuramoto/1", "kuramoto/2"), ("kuramoto/3", "kuramoto/4")]
    with pytest.raises(NetPlanError, match="share one process"):
        plan(_scenario([{"src": "kuramoto/1", "delay_s": 0.1}], launch={"agents_per_process": 2}))


@pytest.mark.parametrize(("links", "message"), [
    ([{"src": "kuramoto/1", "dst": "kuramoto/2", "delay_s": 0.1}], "src → dst subset"),
    ([{"burst": {"p_enter": 0.1, "p_leave": 0.5}}], "burst is emulated-only"),
    ([{"src": "kuramoto/1", "down": [[1.0, 2.0]]}], "down is emulated-only"),
    # a message 1 → 4 would cross both sides (up of 1, down of 4) but first-match gives it rule 0 alone
    ([{"dst": "kuramoto/4", "delay_s": 0.1}, {"src": "kuramoto/1", "delay_s": 0.2}], "kuramoto/1 → kuramoto/4"),
])
def test_what_a_per_uplink_network_cannot_express_is_refused(links: list[dict[str, Any]], message: str) -> None:
    with pytest.raises(NetPlanError, match=message):
        plan(_scenario(links))


def test_peer_mode_and_the_engine_are_refused() -> None:
    with pytest.raises(NetPlanError, match=r"bus\.mode"):
        plan(_scenario([], bus={"mode": "peer"}))
    with pytest.raises(NetPlanError, match="engine"):
        plan(_scenario([], run={"mode": "engine"}))


def test_children_run_in_their_namespaces_agents_against_their_relay(tmp_path: Path) -> None:
    p = plan(_scenario([]))
    net = RealNetwork(p, tmp_path)
    agent = net.wrap(["python", "-m", "gridswarm", "agent", "--scenario", "s.toml", "--id", "kuramoto/3"])
    u = p.uplink_of("kuramoto/3")
    assert agent[:4] == ["ip", "netns", "exec", u.ns]
    assert agent[-2:] == ["--set", f'bus.connect=["tcp/{u.hub_addr}:7000"]']
    assert net.wrap(["python", "-m", "gridswarm", "router"])[:4] == ["ip", "netns", "exec", p.hub]
