"""Namespaces, veth pairs, nft loss and tbf rates of a run's network: built idempotently, removed without a
trace, and clear errors when the machine cannot do it. Needs root (skipped otherwise)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from support import gridswarm, processes_mentioning

from gridswarm.config.scenario import scenario_from_dict
from gridswarm.coordinator.net import netns
from gridswarm.coordinator.net.netns import NetCommandError, NetUnavailable, bring_up, namespaces, tear_down
from gridswarm.coordinator.net.plan import RealNetwork, plan

pytestmark = pytest.mark.timeout(180)  # a few s idle; CLI start-up is slow when the machine is loaded

try:
    netns.require(loss=True, rate=True)
except NetUnavailable as exc:
    pytest.skip(str(exc), allow_module_level=True)


def _plan(name: str, links: list[dict[str, Any]], n: int = 3):
    return plan(scenario_from_dict({
        "run": {"name": name, "family": "kuramoto", "dt": 0.01, "duration": 1.0, "mode": "realtime"},
        "bus": {"mode": "client", "rendezvous": "tcp/127.0.0.1:7600"},
        "kuramoto": {"n": n}, "net": {"links": links}}))


def _addresses(ns: str, ifname: str) -> list[str]:
    out = netns.run(["ip", "-n", ns, "-j", "addr", "show", "dev", ifname]).stdout
    return [a["local"] for link in json.loads(out) for a in link["addr_info"]]


def test_bring_up_twice_is_one_network_and_down_twice_leaves_nothing(tmp_path: Path) -> None:
    p = _plan("nsidem", [{"src": "kuramoto/2", "loss": 0.2}])
    net = RealNetwork(p, tmp_path, owner=os.getpid())
    try:
        net.up()
        net.up()  # again: the same network, not a second one
        assert namespaces(f"gs-{p.tag}-") == sorted(p.namespaces)
        lossy = p.uplink_of("kuramoto/2")
        for u in p.uplinks:
            assert _addresses(u.ns, "eth0") == [u.addr] and _addresses(p.hub, u.hub_if) == [u.hub_addr]
            # over its veth to its relay listener in the hub; a lost SYN is retried after 1, 2, 4 s: 8 s gives the
            # lossy uplink four tries (fails 0.2⁴ = 0.16 % of the time instead of 4 % with one retry)
            netns.connect_in(u.ns, u.hub_addr, 7000, timeout_s=8.0 if u is lossy else 2.0)
        rules = netns.run(netns.in_ns(p.hub, "nft", "list", "table", "inet", "gridswarm")).stdout
        assert f'iifname "{lossy.hub_if}"' in rules and "< 200000" in rules and rules.count("drop") == 1
        assert set(netns.loss_counters(p.hub)) == {lossy.hub_if}
        assert netns.loss_counters(lossy.ns) == {}  # nothing lost on its way down
    finally:
        net.down()
        report = net.down()  # again: nothing to do, no error
    assert namespaces(f"gs-{p.tag}-") == [] and not (netns.STATE_DIR / f"{p.tag}.json").exists()
    assert processes_mentioning(str(tmp_path)) == []  # the relay is gone
    assert report["counters"] == {}
    assert json.loads((tmp_path / "net" / "relay.json").read_text())  # it stopped cleanly and reported


def test_tbf_caps_the_rate_of_what_leaves_a_veth(tmp_path: Path) -> None:
    """2 Mbit/s on the agent's end: a TCP bulk transfer for 1.5 s through it averages at most the cap."""
    p = _plan("nsrate", [], n=2)
    bring_up(p, owner=os.getpid())
    try:
        u = p.uplinks[0]
        netns.set_rate(u.ns, "eth0", 2e6)
        qdisc = netns.run(["tc", "-n", u.ns, "qdisc", "show", "dev", "eth0"]).stdout
        assert "tbf" in qdisc and "2Mbit" in qdisc, qdisc
        sink = subprocess.Popen(netns.in_ns(p.hub, sys.executable, "-c", (
            "import socket, sys, time\n"
            f"s = socket.create_server(('{u.hub_addr}', 7100)); print('up', flush=True); c, _ = s.accept()\n"
            "n, t0 = 0, None\n"
            "while d := c.recv(65536):\n"
            "    t0 = t0 or time.monotonic(); n += len(d)\n"
            "print(8 * n / (time.monotonic() - t0))")), stdout=subprocess.PIPE, text=True)
        assert sink.stdout.readline().strip() == "up"
        subprocess.run(netns.in_ns(u.ns, sys.executable, "-c", (
            "import socket, time\n"
            f"c = socket.create_connection(('{u.hub_addr}', 7100)); end = time.monotonic() + 1.5\n"
            "while time.monotonic() < end: c.sendall(b'x' * 65536)\n"
            "c.close()")), check=True, timeout=30)
        rate = float(sink.communicate(timeout=30)[0])
    finally:
        tear_down(p.tag)
    print(f"measured {rate / 1e6:.2f} Mbit/s through a 2 Mbit/s cap")
    # the socket buffers still draining at the cap after the sender stops stretch the measurement, and the
    # payload excludes headers, so it reads a little under the cap; an unlimited veth moves gigabits
    assert 1.0e6 < rate < 2.2e6, rate


def test_missing_root_or_tools_are_named_with_the_fix(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    os.seteuid(65534)  # reversible: the saved uid stays root
    try:
        with pytest.raises(NetUnavailable, match="root"):
            netns.require()
    finally:
        os.seteuid(0)
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "ip").symlink_to(shutil.which("ip"))
    monkeypatch.setenv("PATH", str(bin_dir))
    netns.require()  # ip alone is enough without loss or rates
    with pytest.raises(NetUnavailable, match=r"`nft` \(apt-get install -y nftables\)"):
        netns.require(loss=True)
    with pytest.raises(NetUnavailable, match="`tc`"):
        netns.require(rate=True)
    monkeypatch.undo()
    with pytest.raises(NetCommandError, match="gs-no-such-ns"):
        netns.add_veth("gs-no-such-ns", "a0", "gs-no-such-ns2", "eth0", "10.77.0.1/30", "10.77.0.2/30")


def test_net_cli_cleans_what_dead_runs_left_and_keeps_live_and_manual_ones(tmp_path: Path) -> None:
    """`net up` (manual: no owner), a network whose owner is alive and one whose owner died: `net status` tells
    them apart, `net clean` removes only the dead one's, `net down` the manual one."""
    dead = subprocess.Popen(["true"])
    dead.wait()
    crashed, live = _plan("nscrashed", [], n=2), _plan("nslive", [], n=2)
    bring_up(crashed, owner=dead.pid)
    bring_up(live, owner=os.getpid())
    scenario = tmp_path / "manual.toml"
    scenario.write_text('[run]\nname = "nsmanual"\nfamily = "kuramoto"\ndt = 0.01\nduration = 1.0\n'
                        "[kuramoto]\nn = 2\n[[net.links]]\nsrc = \"kuramoto/1\"\ndelay_s = 0.1\n")
    manual = ""
    try:
        shown = gridswarm("net", "up", str(scenario), "--out", str(tmp_path / "out")).stdout
        manual = shown.split("tag ", 1)[1].split(",", 1)[0]
        assert "up: 100 ms" in shown and shown.count("ip netns exec") == 5  # router, coordinator, recorder, 2
        time.sleep(1.0)  # the relay outlives `net up`: it serves the processes started by hand from now on
        relay_dir = tmp_path / "out" / "net"
        assert processes_mentioning(str(relay_dir)) and not (relay_dir / "relay.json").exists(), (
            (relay_dir / "relay.log").read_text())
        status = {n["tag"]: n for n in json.loads(gridswarm("net", "status", "--json").stdout)}
        assert status[crashed.tag]["stale"] and not status[live.tag]["stale"] and not status[manual]["stale"]
        assert sorted(status[crashed.tag]["namespaces"]) == sorted(crashed.namespaces)
        gridswarm("net", "clean")
        assert namespaces(f"gs-{crashed.tag}-") == [] and not (netns.STATE_DIR / f"{crashed.tag}.json").exists()
        assert namespaces(f"gs-{live.tag}-") == sorted(live.namespaces) and len(namespaces(f"gs-{manual}-")) == 3
        gridswarm("net", "down", manual)
        assert namespaces(f"gs-{manual}-") == [] and processes_mentioning(str(tmp_path)) == []  # its relay too
    finally:
        for tag in (crashed.tag, live.tag, manual):
            if tag:
                tear_down(tag)
