"""Printing a run's summary as a short table (rich)."""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from gridswarm.runtime.intake import STEPS_QUEUED
from gridswarm.wire import MAX_PAYLOAD_BYTES


def elided(items: list[Any], keep: int) -> tuple[list[Any], int, list[Any]]:
    """The first and last ``keep // 2`` of ``items`` and how many lie between them (0: all are shown), so a long
    table says what it leaves out instead of dropping rows silently."""
    if len(items) <= keep:
        return items, 0, []
    half = keep // 2
    return items[:half], len(items) - 2 * half, items[-half:]


KEEP_UP = 0.01  # real time keeps up while at most this share of steps end after the next one is due


def counted(n: int, one: str, many: str | None = None) -> str:
    """``1 agent``, ``2 agents``, ``1 process``: the summary's lines are read by people, often of one thing."""
    return f"{n} {one}" if n == 1 else f"{n} {many or one + 's'}"


def frozen(summary: dict[str, Any]) -> list[str]:
    """The agents a scheduled freeze stopped: once thawed, every step they catch up on is late — the freeze's, not
    the machine's."""
    return sorted({f["target"] for f in summary.get("faults", {}).get("scheduled", []) if f["action"] == "freeze"})


def late_share(summary: dict[str, Any]) -> tuple[float, float] | None:
    """Real time: the share of steps whose work ended after the next step was due, mean over processes and the
    worst one (None for lockstep, or when no process is left to judge). Per process, not per agent: the agents of
    a shard host share its clock. Over the ticks each one stepped (all k = 0 … steps, unless the run stopped
    early), and without the processes of `frozen` agents."""
    if summary["mode"] != "realtime":
        return None
    held = set(frozen(summary))
    excused = {a["pid"] for a in summary["agents"] if a["id"] in held}
    per_process = {a["pid"]: a["overruns"] / (a["steps"] + 1) for a in summary["agents"]
                   if a["pid"] is not None and a["pid"] not in excused}  # no pid: it never reported
    if not per_process:
        return None
    shares = list(per_process.values())
    return sum(shares) / len(shares), max(shares)


def cpu_share(summary: dict[str, Any], host: str | None = None, cores: int | None = None) -> float | None:
    """The share of this machine's cores the run's agents and coordinator kept busy while it stepped (not the
    recorder, which reports no CPU time), or None when some agent ran elsewhere or reported none (the other
    hosts' cores are not known)."""
    host = host or socket.gethostname()
    agents, coordinator = summary["agents"], summary.get("coordinator", {})
    if not agents or summary["duration_s"] <= 0 or any(a.get("host") != host or a.get("cpu_s") is None for a in agents):
        return None
    per_process = {a["pid"]: a["cpu_s"] for a in agents}  # a shard host's agents all report its process's
    busy = sum(per_process.values()) + coordinator.get("cpu_s", 0.0)
    return busy / (summary["duration_s"] * (cores or os.cpu_count() or 1))


def print_summary(summary: dict[str, Any], out: Path, console: Console | None = None) -> None:
    console = console or Console()
    agents = summary["agents"]
    table = Table(title=f"{summary['run_id']} · {summary['mode']} · {summary['steps']} steps of {summary['dt']} s")
    for col in ("agent", "pid", "state", "published", "received", "dropped", "overruns"):
        table.add_column(col, justify="left" if col in ("agent", "state") else "right")
    head, hidden, tail = elided(agents, 12)

    def row(a: dict[str, Any]) -> None:
        dropped = sum(a["dropped"].values())
        table.add_row(a["id"], str(a["pid"]), a["state"], str(a["published"]), str(a["received"]), str(dropped),
                      str(a["overruns"]))

    for a in head:
        row(a)
    if hidden:
        table.add_row("…", f"{hidden} more", *[""] * 5)
    for a in tail:
        row(a)
    console.print(table)
    rec = summary.get("recorder")
    recorded = (f"recorded {rec.get('recorded', 0)} messages, {sum(rec.get('missing', {}).values())} missing → "
                f"{out / 'run.mcap'}, " if rec is not None else "not recorded (record.enabled = false) → ")
    processes = counted(len({a["pid"] for a in agents}), "process", "processes")
    console.print(f"{counted(len(agents), 'agent')}, {processes}, {summary['duration_s']:.2f} s "
                  f"wall · {recorded}{out / 'summary.json'}")
    late = late_share(summary)
    held = frozen(summary)
    besides = f" (not counting {', '.join(held)}, frozen by faults.schedule)" if held else ""
    busy = cpu_share(summary) if late is not None else None
    cores = f"{os.cpu_count()} cores"
    load = "" if busy is None else f"; its agents and coordinator kept {busy:.0%} of this machine's {cores} busy"
    if late is not None and late[0] > KEEP_UP:
        console.print(
            f"[yellow]real time did not keep up: {late[0]:.1%} of steps ended after the next one was due (worst "
            f"process {late[1]:.1%}){besides}{load}, so the agents' delays include this machine's; use shard hosts "
            "(launch.agents_per_process with launch.batch = true), a larger run.dt or fewer agents[/yellow]")
    elif late is not None:
        console.print(f"real time kept up: {late[0]:.1%} of steps late (worst process {late[1]:.1%}){besides}{load}")
    for p in summary.get("faults", {}).get("never_fired", []):
        console.print(f"[yellow]scheduled fault never fired: {p['action']} {p['target'] or 'router'} at t = "
                      f"{p['t']:g} s — {p['why']}[/yellow]")
    unsent = [a for a in agents if a.get("links_unsent")]
    if unsent:
        console.print(
            f"[yellow]link reports of {counted(len(unsent), 'agent')} were not sent: each listed more senders than one "
            f"message of {MAX_PAYLOAD_BYTES // 1024} KiB carries (all-to-all beyond ≈ 1 400 agents), so the recording "
            "has no link statistics for them[/yellow]")
    full = [a for a in agents if a.get("intake_full")]
    if full:
        console.print(
            f"[yellow]the queue of states of {counted(len(full), 'agent')} filled up ({STEPS_QUEUED} steps of every "
            "sender's states) while they were late: what it dropped counts as lost in their link statistics, though "
            "the network delivered it[/yellow]")
