"""Linux network namespaces for real-impairment runs: create and destroy them, wire them with veth pairs, drop
a random fraction of packets with nftables, cap rates with ``tbf``, read the kernel's counters; bring a
`NetPlan` up and down, and keep a record of which run owns which namespaces (for ``gridswarm net clean``).

Everything lives inside namespaces this module creates, named ``gs-<tag>-…``: addresses are only ever set on
interfaces inside them and nothing touches the host's own namespace, so removing a run's namespaces removes
its links, addresses, qdiscs and nft tables with them. Processes still inside a namespace would keep it alive
unseen, so `delete_namespace` ends them (by pid, from ``ip netns pids``) before deleting it.

Every operation is idempotent: adding what exists replaces it, deleting what is gone does nothing.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gridswarm.errors import GridswarmError

if TYPE_CHECKING:
    from gridswarm.coordinator.net.plan import NetPlan

PREFIX = "gs-"  # every namespace a run creates starts with it (`gridswarm net clean` relies on it)
NFT_TABLE = "gridswarm"
NS_IF = "eth0"  # an agent namespace's end of its veth
_CLONE_NEWNET = 0x40000000
_LOSS_SCALE = 1_000_000  # nft numgen modulus: loss resolved to 1 ppm


class NetUnavailable(GridswarmError):
    """The machine cannot build a real network: says what is missing and how to get it."""

    def __init__(self, missing: Iterable[str]) -> None:
        self.missing = list(missing)
        super().__init__("--net real cannot run here:\n" + "\n".join(f"  - {m}" for m in self.missing))


class NetCommandError(GridswarmError):
    def __init__(self, command: list[str], stderr: str) -> None:
        super().__init__(f"`{' '.join(command)}` failed: {stderr.strip() or 'no message'}")


def require(loss: bool = False, rate: bool = False) -> None:
    """Raise `NetUnavailable` unless this process can create namespaces (and set loss / rates if asked)."""
    missing = []
    if os.geteuid() != 0:
        missing.append("root (namespaces, veth pairs and nftables need CAP_NET_ADMIN): run as root")
    tools = [("ip", "iproute2", True), ("nft", "nftables", loss), ("tc", "iproute2", rate)]
    missing += [f"`{tool}` (apt-get install -y {pkg})" for tool, pkg, needed in tools
                if needed and shutil.which(tool) is None]
    if missing:
        raise NetUnavailable(missing)


def run(command: list[str], input_text: str | None = None, check: bool = True) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(command, input=input_text, capture_output=True, text=True, check=False)
    if check and proc.returncode != 0:
        raise NetCommandError(command, proc.stderr)
    return proc


def in_ns(ns: str, *command: str) -> list[str]:
    """``command`` run inside namespace ``ns``."""
    return ["ip", "netns", "exec", ns, *command]


# -- namespaces ------------------------------------------------------------------------------------------------
def namespaces(prefix: str = PREFIX) -> list[str]:
    """Names of the namespaces that start with ``prefix``."""
    out = run(["ip", "-j", "netns", "list"]).stdout.strip()
    return sorted(n["name"] for n in json.loads(out or "[]") if n["name"].startswith(prefix))


def add_namespace(ns: str) -> None:
    """A fresh namespace with its loopback up and IPv6 off (an existing one of that name is destroyed first)."""
    delete_namespace(ns)
    run(["ip", "netns", "add", ns])
    # IPv6 would add neighbour discovery chatter to the links (and to the loss counters); links are IPv4
    run(in_ns(ns, "sysctl", "-qw", "net.ipv6.conf.all.disable_ipv6=1", "net.ipv6.conf.default.disable_ipv6=1"))
    run(["ip", "-n", ns, "link", "set", "lo", "up"])


def pids(ns: str) -> list[int]:
    proc = run(["ip", "netns", "pids", ns], check=False)
    return [int(p) for p in proc.stdout.split()] if proc.returncode == 0 else []


def end_processes(spaces: Iterable[str], grace_s: float = 2.0) -> None:
    """End every process inside ``spaces``, all at once: SIGTERM, then SIGKILL after ``grace_s``. A process
    left inside would keep its namespace alive, unseen, after ``ip netns del``."""
    spaces = list(spaces)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        inside = [pid for ns in spaces for pid in pids(ns)]
        for pid in inside:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, sig)
        deadline = time.monotonic() + grace_s
        while inside and time.monotonic() < deadline:
            time.sleep(0.05)
            inside = [pid for ns in spaces for pid in pids(ns)]
        if not inside:
            return


def delete_namespace(ns: str, grace_s: float = 2.0) -> None:
    """End the processes inside ``ns``, then delete it (nothing to do if it does not exist)."""
    if ns not in namespaces(ns):
        return
    end_processes([ns], grace_s)
    run(["ip", "netns", "del", ns])


# -- links -----------------------------------------------------------------------------------------------------
def add_veth(hub: str, hub_if: str, ns: str, ns_if: str, hub_addr: str, ns_addr: str) -> None:
    """A veth pair created straight inside the two namespaces (never in the host's), addressed (CIDR) and up."""
    run(["ip", "-n", hub, "link", "del", hub_if], check=False)  # idempotent; takes the peer with it
    run(["ip", "-n", hub, "link", "add", hub_if, "type", "veth", "peer", "name", ns_if, "netns", ns])
    for where, ifname, addr in ((hub, hub_if, hub_addr), (ns, ns_if, ns_addr)):
        run(["ip", "-n", where, "addr", "replace", addr, "dev", ifname])
        run(["ip", "-n", where, "link", "set", ifname, "up"])


def loss_rules(loss: Mapping[str, float]) -> str:
    """The nft table dropping a random fraction ``loss[ifname]`` of the packets *arriving* on each interface;
    each interface's packets are counted first, then the dropped ones (`loss_counters`).

    Arriving, never leaving: a packet dropped on its way out of a namespace is a local send failure that TCP
    simply retries (no retransmission, no loss to speak of); dropped at the far end of the wire it is lost in
    the network, and the sender has to notice and retransmit."""
    rules = []
    for ifname, p in loss.items():
        if p > 0:
            drop = f"numgen random mod {_LOSS_SCALE} < {round(p * _LOSS_SCALE)} counter drop"
            rules += [f'    iifname "{ifname}" counter', f'    iifname "{ifname}" {drop}']
    body = "\n".join(rules)
    return (f"table inet {NFT_TABLE} {{\n  chain arriving {{\n"
            f"    type filter hook prerouting priority 0; policy accept;\n{body}\n  }}\n}}\n")


def set_loss(ns: str, loss: Mapping[str, float]) -> None:
    """Random IP-level loss of packets arriving in ``ns``, per interface (replacing any before; all 0 removes)."""
    run(in_ns(ns, "nft", "delete", "table", "inet", NFT_TABLE), check=False)
    if any(p > 0 for p in loss.values()):
        run(in_ns(ns, "nft", "-f", "-"), input_text=loss_rules(loss))


def loss_counters(ns: str) -> dict[str, dict[str, int]]:
    """Per interface with a loss rule in ``ns``: packets arrived and dropped so far."""
    proc = run(in_ns(ns, "nft", "-j", "list", "table", "inet", NFT_TABLE), check=False)
    if proc.returncode != 0:
        return {}
    counts: dict[str, list[int]] = {}
    for item in json.loads(proc.stdout)["nftables"]:
        if rule := item.get("rule"):
            ifname = next(e["match"]["right"] for e in rule["expr"] if "match" in e)
            packets = next(e["counter"]["packets"] for e in rule["expr"] if "counter" in e)
            counts.setdefault(ifname, []).append(packets)
    return {ifname: {"packets": c[0], "dropped": c[1]} for ifname, c in counts.items()}


def tcp_counters(ns: str) -> dict[str, int]:
    """The kernel's TCP counters of namespace ``ns``: segments sent, retransmitted, tail-loss probes and
    retransmission timeouts — what TCP made of the loss below it."""
    tables: dict[str, dict[str, int]] = {}
    for name in ("snmp", "netstat"):
        lines = run(in_ns(ns, "cat", f"/proc/net/{name}")).stdout.splitlines()
        for head, values in zip(lines[::2], lines[1::2], strict=False):
            kind, *keys = head.split()
            tables[kind] = dict(zip(keys, map(int, values.split()[1:]), strict=True))
    tcp, ext = tables.get("Tcp:", {}), tables.get("TcpExt:", {})
    return {"out_segs": tcp.get("OutSegs", 0), "retrans_segs": tcp.get("RetransSegs", 0),
            "loss_probes": ext.get("TCPLossProbes", 0), "timeouts": ext.get("TCPTimeouts", 0)}


def set_rate(ns: str, ifname: str, rate_bps: float | None) -> None:
    """Cap what leaves ``ifname`` at ``rate_bps`` bit/s with a token bucket (None removes the cap)."""
    run(["ip", "-n", ns, "link", "set", ifname, "up"])
    run(["tc", "-n", ns, "qdisc", "del", "dev", ifname, "root"], check=False)
    if rate_bps:
        burst = max(3028, round(rate_bps / 8 * 0.01))  # 10 ms at line rate, at least two full frames
        run(["tc", "-n", ns, "qdisc", "add", "dev", ifname, "root", "tbf", "rate", f"{round(rate_bps)}bit",
             "burst", str(burst), "latency", "200ms"])


# -- reaching into a namespace from this process ---------------------------------------------------------------
def connect_in(ns: str, host: str, port: int, timeout_s: float = 2.0) -> None:
    """Open and close a TCP connection to ``host:port`` inside ``ns``; raises OSError if nothing listens.

    The socket is made by a short-lived thread that enters ``ns`` with setns(2), which moves only that thread:
    the rest of the process stays where it was."""
    failure: list[BaseException] = []

    def probe() -> None:
        libc = ctypes.CDLL(None, use_errno=True)
        try:
            with open(f"/run/netns/{ns}") as f:
                if libc.setns(f.fileno(), _CLONE_NEWNET) != 0:
                    raise OSError(ctypes.get_errno(), f"setns into {ns} failed")
            socket.create_connection((host, port), timeout=timeout_s).close()
        except BaseException as exc:  # handed to the caller's thread
            failure.append(exc)

    thread = threading.Thread(target=probe, name=f"probe-{ns}", daemon=True)
    thread.start()
    thread.join(timeout_s + 5.0)
    if failure:
        raise failure[0]
    if thread.is_alive():
        raise TimeoutError(f"probe of {host}:{port} in {ns} did not return")


# -- a run's network -------------------------------------------------------------------------------------------
STATE_DIR = Path("/run/gridswarm-net")  # one JSON per live run network: who owns it (`gridswarm net status`)


def _state_path(tag: str) -> Path:
    return STATE_DIR / f"{tag}.json"


def bring_up(plan: NetPlan, owner: int | None) -> None:
    """Namespaces, veth pairs, loss and rates of ``plan``; whatever the run's tag had before goes first.
    ``owner``: the pid the network lives for (None: until `gridswarm net down`)."""
    sides = [s for u in plan.uplinks for s in (u.up, u.down)]
    require(loss=any(s.loss > 0 for s in sides), rate=any(s.rate_bps for s in sides))
    tear_down(plan.tag)
    STATE_DIR.mkdir(parents=True, exist_ok=True)  # written first: a crash mid-way still leaves a record
    _state_path(plan.tag).write_text(json.dumps({"run": plan.run, "tag": plan.tag, "owner": owner,
                                                 "namespaces": plan.namespaces}))
    try:
        add_namespace(plan.hub)
        for u in plan.uplinks:
            add_namespace(u.ns)
            add_veth(plan.hub, u.hub_if, u.ns, NS_IF, f"{u.hub_addr}/30", f"{u.addr}/30")
            set_loss(u.ns, {NS_IF: u.down.loss})  # lost arriving at the agent
            if u.up.rate_bps:
                set_rate(u.ns, NS_IF, u.up.rate_bps)
            if u.down.rate_bps:
                set_rate(plan.hub, u.hub_if, u.down.rate_bps)
        set_loss(plan.hub, {u.hub_if: u.up.loss for u in plan.uplinks})  # lost arriving in the hub
    except BaseException:
        tear_down(plan.tag)
        raise


def tear_down(tag: str) -> list[str]:
    """Delete every namespace of run ``tag`` (ending the processes inside) and its record; returns them."""
    gone = namespaces(f"{PREFIX}{tag}-")
    end_processes(gone)
    for ns in gone:
        delete_namespace(ns)
    _state_path(tag).unlink(missing_ok=True)
    return gone


def _alive(pid: int | None) -> bool:
    if pid is None:
        return True  # a manual `net up` lives until `net down`
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a killed owner its parent has not reaped yet is a zombie: gone all the same
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def live_networks() -> list[dict[str, Any]]:
    """Every run network on this machine: recorded ones, and namespaces with our prefix but no record."""
    found: dict[str, dict[str, Any]] = {}
    for path in sorted(STATE_DIR.glob("*.json")) if STATE_DIR.is_dir() else []:
        with contextlib.suppress(OSError, ValueError):
            found[path.stem] = {**json.loads(path.read_text()), "namespaces": []}
    for ns in namespaces():
        tag = ns.removeprefix(PREFIX).split("-", 1)[0]
        found.setdefault(tag, {"run": None, "tag": tag, "owner": -1, "namespaces": []})["namespaces"].append(ns)
    for net in found.values():
        net["stale"] = net["owner"] == -1 or not _alive(net["owner"])
    return list(found.values())


def clean_stale() -> list[str]:
    """Tear down every network whose owner is gone (a launcher killed by SIGKILL cannot); returns the
    namespaces removed. `gridswarm net clean` does this on demand, every real network's start does it first."""
    return [ns for n in live_networks() if n["stale"] for ns in tear_down(n["tag"])]


if __name__ == "__main__":  # what the relay of a killed launcher runs: `gridswarm net clean`, minus the CLI
    removed = clean_stale()
    print(f"removed {len(removed)} namespaces" + (f": {', '.join(removed)}" if removed else ""))
