"""`--net real`: agents in their own network namespaces, each behind its own delaying relay and lossy veth, a
router, coordinator and recorder in the hub — real processes, real TCP, real kernel packet drops.

The launcher builds the network itself (`real_network`): every child's command goes through `RealNetwork.wrap`,
the router check through `probe`. Run as a script (``python tests/swarm/test_netns_run.py SCENARIO OUT
[--set …]``) it is the process the SIGINT test interrupts.
"""

from __future__ import annotations

import collections
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support import processes_mentioning

from gridswarm.coordinator.launch import launcher
from gridswarm.coordinator.net.netns import STATE_DIR, NetUnavailable, namespaces, require, run
from gridswarm.coordinator.net.plan import run_tag
from gridswarm.coordinator.record.reader import iter_messages

pytestmark = [pytest.mark.timeout(240)]  # ~20 s idle; process start-up alone takes minutes at load 100

SCENARIO = """
[run]
name = "netreal"
family = "kuramoto"
seed = 5
dt = 0.01
duration = {duration}
mode = "realtime"
[bus]
mode = "client"
[kuramoto]
n = 4
coupling = 1.0
graph = "all"
[[net.links]]
src = "kuramoto/1"
delay_s = 0.25
[[net.links]]
src = "kuramoto/2"
loss = 0.1
"""


def _launch_real(path: Path, out: Path, sets: list[str]) -> dict:
    """What ``gridswarm run PATH --net real`` does: the launcher builds the network and wraps every child."""
    return launcher.launch(launcher.resolve(path, None, [*sets, "net.mode=real"]), out)


def _leftovers(out: Path, run_id: str) -> dict[str, list]:
    tag = run_tag(run_id)
    tables = run(["nft", "list", "tables"]).stdout.split()
    return {"namespaces": namespaces(f"gs-{tag}-"), "processes": processes_mentioning(str(out)),
            "state": [str(p) for p in STATE_DIR.glob(f"{tag}.json")], "host nft tables": [
                t for t in tables if t.startswith("gridswarm")]}


def _run_id(out: Path) -> str:
    return json.loads((out / "net" / "plan.json").read_text())["run"]


@pytest.fixture(scope="module")
def real_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    try:
        require(loss=True)
    except NetUnavailable as exc:
        pytest.skip(str(exc))
    tmp = tmp_path_factory.mktemp("netreal")
    path = tmp / "netreal.toml"
    path.write_text(SCENARIO.format(duration=5.0))
    out = tmp / "run"
    t0 = time.monotonic()
    _launch_real(path, out, [])
    print(f"real run took {time.monotonic() - t0:.1f} s")
    return out


def _links(out: Path) -> dict[tuple[str, str], dict]:
    """(src, dst) → the receiver's last report on that link."""
    last = {}
    for m in iter_messages(out / "run.mcap"):
        if m.envelope and m.envelope.type == "agent.links":
            body = m.envelope.body
            for i, src in enumerate(body["src"]):
                last[(src, m.envelope.src)] = {k: body[k][i] for k in body if k not in ("src", "channel")}
    return last


def _recorder_latency(out: Path) -> dict[str, dict[int, float]]:
    lat: dict[str, dict[int, float]] = collections.defaultdict(dict)
    for m in iter_messages(out / "run.mcap"):
        if m.envelope and m.envelope.type == "kuramoto.state":
            lat[m.envelope.src][m.envelope.seq] = (m.log_time_ns - m.envelope.t_pub) / 1e6
    return lat


def _report(out: Path) -> dict:
    return json.loads((out / "net" / "report.json").read_text())


def test_configured_delay_is_measured_at_the_receivers(real_run: Path) -> None:
    """250 ms on kuramoto/1's uplink only: on the links from kuramoto/1, receive − t_pub has p50 = 250 ± 20 ms
    above the same receiver's p50 from a clean sender, and never under 250 ms.

    Why relative to the clean link: every message also waits for the sender, relay, router and receiver
    processes to be scheduled — ~2 ms on an idle machine, but 30–80 ms at the load averages of 50–100 seen
    here while other engineers run their suites, which would fail an absolute 250 ± 20. That wait is common
    to both links of one receiver; the difference is the delay the network adds. p50, not p99: stalls move
    the tail by hundreds of ms but the median only if most messages are late."""
    links = _links(real_run)
    for dst, clean in (("kuramoto/2", "kuramoto/3"), ("kuramoto/3", "kuramoto/4"), ("kuramoto/4", "kuramoto/3")):
        delayed, base = links[("kuramoto/1", dst)]["delay_p50_ms"], links[(clean, dst)]["delay_p50_ms"]
        assert delayed >= 248 and 230 <= delayed - base <= 270, (dst, delayed, base)
    assert links[("kuramoto/4", "kuramoto/1")]["delay_p50_ms"] < 200  # kuramoto/1's down side is not delayed
    held = _report(real_run)["relay"][_uplink_ns(real_run, "kuramoto/1")]["up"]
    assert 249 <= held["hold_p50_ms"] <= 270, held  # the relay's own measure: its hold never undershoots


def _uplink_ns(out: Path, agent: str) -> str:
    plan = _report(out)["plan"]
    return next(u["ns"] for u in plan["uplinks"] if agent in u["agents"])


def test_ip_loss_becomes_tcp_retransmission_delay_not_message_loss(real_run: Path) -> None:
    """10 % of the packets from kuramoto/2 are dropped as they arrive in the hub. The kernel counts the drops
    and TCP's retransmissions; messages are not lost (but for what congestion sheds); the links from kuramoto/2
    get a retransmission tail."""
    report = _report(real_run)
    hub, lossy = report["plan"]["hub"], _uplink_ns(real_run, "kuramoto/2")
    hub_if = next(u["hub_if"] for u in report["plan"]["uplinks"] if u["ns"] == lossy)
    ip = report["counters"][hub]["ip"]
    assert set(ip) == {hub_if}
    dropped = ip[hub_if]["dropped"]
    assert ip[hub_if]["packets"] > 500 and 0.06 <= dropped / ip[hub_if]["packets"] <= 0.14, ip  # binomial: ±4σ
    retrans = {ns: c["tcp"]["retrans_segs"] for ns, c in report["counters"].items() if ns != hub}
    # drops hit data and the ACKs of the other direction; lost data segments are retransmitted
    assert retrans[lossy] >= 0.25 * dropped, (retrans, dropped)
    assert all(n <= 3 for ns, n in retrans.items() if ns != lossy), retrans

    links = _links(real_run)
    # at message level (seq gaps) TCP hides the loss, all but what congestion sheds: real-time states go out with
    # Zenoh's DROP congestion control, and the burst a retransmission stall releases can find a queue full (one
    # state of ≈ 500 on one link, in about one run of four on a loaded machine). What the sender sheds never
    # leaves it, so each of its receivers misses the same states (seen: 3 on each of kuramoto/2's three links):
    # they are counted once, at the link that missed most. An order of magnitude under the packets dropped, or the
    # IP loss has become message loss. Received < 600 only by what was in flight at the end
    shed = {src: max(v["lost"] for (s, _), v in links.items() if s == src) for src, _ in links}
    assert 10 * sum(shed.values()) <= dropped and all(v["lost"] <= 0.01 * v["received"] for v in links.values()), links
    assert all(v["duplicated"] == 0 and v["received"] >= 400 for v in links.values()), links
    print("\nlink delays, ms (p50 / p99):")
    for (src, dst), v in sorted(links.items()):
        print(f"  {src} → {dst}: {v['delay_p50_ms']:.1f} / {v['delay_p99_ms']:.1f}")
    # How long a lost segment holds the stream up is Linux's choice: fast retransmit or RACK-TLP recover most
    # within a few round trips (10–30 ms here), only a lost retransmission waits for the 200 ms timeout — so no
    # tail length is asserted per receiver, whose own scheduling noise on a loaded machine is as long.
    # Per step, the same step's messages from a lossy and a clean sender, both seen by the recorder behind
    # their uplinks: stalls of the hub (router, relay, recorder) hit both alike and cancel out.
    lat = _recorder_latency(real_run)
    steps = sorted(set(lat["kuramoto/2"]) & set(lat["kuramoto/3"]) & set(lat["kuramoto/4"]))
    a = {s: np.array([lat[s][k] for k in steps]) for s in ("kuramoto/2", "kuramoto/3", "kuramoto/4")}
    late_lossy = float(np.mean(a["kuramoto/2"] - a["kuramoto/3"] > 10.0))
    late_clean = float(np.mean(a["kuramoto/4"] - a["kuramoto/3"] > 10.0))
    print(f"steps whose message trails a clean sender's by > 10 ms: lossy {late_lossy:.3f}, clean {late_clean:.3f}")
    assert late_lossy >= 0.05 and late_lossy >= 3 * late_clean, (late_lossy, late_clean)


def test_nothing_is_left_behind_after_a_run(real_run: Path) -> None:
    assert _leftovers(real_run, _run_id(real_run)) == {
        "namespaces": [], "processes": [], "state": [], "host nft tables": []}


def test_sigint_tears_the_network_down(tmp_path: Path) -> None:
    try:
        require(loss=True)
    except NetUnavailable as exc:
        pytest.skip(str(exc))
    path = tmp_path / "long.toml"
    path.write_text(SCENARIO.format(duration=60.0))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, __file__, str(path), str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=Path(__file__).parent,
                            env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])})  # tests/support.py
    log = out / "logs" / "coordinator.log"
    deadline = time.monotonic() + 60
    while not (log.exists() and "ready after" in log.read_text()):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.1)
    run_id = _run_id(out)
    assert len(namespaces(f"gs-{run_tag(run_id)}-")) == 5  # hub + four agents, while stepping
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert _leftovers(out, run_id) == {"namespaces": [], "processes": [], "state": [], "host nft tables": []}
    assert (out / "net" / "report.json").exists()  # torn down by the normal path, not by luck


if __name__ == "__main__":
    args = sys.argv[1:]
    try:
        _launch_real(Path(args[0]), Path(args[1]), [a for a in args[2:] if a != "--set"])
    except KeyboardInterrupt:
        sys.exit(130)
