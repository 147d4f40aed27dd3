"""Printing a run's summary as a short table (rich)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table


def elided(items: list[Any], keep: int) -> tuple[list[Any], int, list[Any]]:
    """The first and last ``keep // 2`` of ``items`` and how many lie between them (0: all are shown), so a long
    table says what it leaves out instead of dropping rows silently."""
    if len(items) <= keep:
        return items, 0, []
    half = keep // 2
    return items[:half], len(items) - 2 * half, items[-half:]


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
    rec = summary.get("recorder", {})
    missing = sum(rec.get("missing", {}).values())
    console.print(
        f"{len(agents)} agents, {len({a['pid'] for a in agents})} processes, {summary['duration_s']:.2f} s wall · "
        f"recorded {rec.get('recorded', 0)} messages, {missing} missing → {out / 'run.mcap'}, {out / 'summary.json'}"
    )
