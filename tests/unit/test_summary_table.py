"""The end of a run's printout: a real-time run says whether it kept up, per process, with what to change."""

from __future__ import annotations

import socket
from pathlib import Path
from typing import Any

from rich.console import Console

from gridswarm.coordinator.report.summary_table import cpu_share, late_share, print_summary


def _summary(mode: str, overruns: dict[str, tuple[int, int]], steps: int = 99) -> dict[str, Any]:
    """agent id → (pid, overruns)."""
    agents = [{"id": a, "pid": pid, "state": "done", "published": steps + 1, "received": 0, "dropped": {},
               "overruns": n, "steps": steps} for a, (pid, n) in overruns.items()]
    return {"run_id": "r", "mode": mode, "steps": steps, "dt": 0.01, "duration_s": 1.0, "agents": agents,
            "recorder": {"recorded": 0, "missing": {}}}


def _printed(summary: dict[str, Any]) -> str:
    console = Console(record=True, width=200)
    print_summary(summary, Path("out"), console)
    return console.export_text()


def test_late_share_is_per_process_over_the_clocks_ticks() -> None:
    # two shard hosts of two agents each (agents of one process share its clock), 100 ticks
    s = _summary("realtime", {"a/1": (10, 50), "a/2": (10, 50), "a/3": (11, 0), "a/4": (11, 0)})
    assert late_share(s) == (0.25, 0.5)
    assert late_share(_summary("lockstep", {"a/1": (10, 50)})) is None


def test_a_run_that_fell_behind_says_so_with_what_to_change() -> None:
    text = _printed(_summary("realtime", {"a/1": (10, 30), "a/2": (11, 2)}))
    assert "real time did not keep up: 16.0% of steps ended after the next one was due (worst process 30.0%)" in text
    assert "launch.agents_per_process" in text and "run.dt" in text


def test_a_run_that_kept_up_says_that_and_lockstep_says_nothing() -> None:
    assert "real time kept up: 0.5% of steps late (worst process 1.0%)" in _printed(
        _summary("realtime", {"a/1": (10, 1), "a/2": (11, 0)}))
    assert "real time" not in _printed(_summary("lockstep", {"a/1": (10, 0)}))


def test_a_run_stopped_early_is_judged_over_the_steps_it_ran() -> None:
    s = _summary("realtime", {"a/1": (10, 30), "a/2": (11, 0), "a/3": (None, 0)}, steps=999)
    for a in s["agents"]:
        a["steps"] = 99 if a["pid"] else 0  # stopped at step 99 of 999; a/3 never reported
    assert late_share(s) == (0.15, 0.3)


def test_a_scheduled_freeze_is_not_blamed_on_the_machine() -> None:
    s = _summary("realtime", {"a/1": (10, 40), "a/2": (11, 0), "a/3": (12, 1)})
    s["faults"] = {"scheduled": [{"action": "freeze", "target": "a/1", "at_t": 1.0}]}
    assert late_share(s) == (0.005, 0.01)
    assert "real time kept up: 0.5% of steps late (worst process 1.0%) (not counting a/1, frozen by " \
           "faults.schedule)" in _printed(s)


def test_counts_of_one_are_said_in_the_singular() -> None:
    one = _summary("lockstep", {"a/1": (10, 0)})
    one["agents"][0]["intake_full"] = 3
    text = " ".join(_printed(one).split())
    assert "1 agent, 1 process," in text and "the queue of states of 1 agent filled up" in text
    assert "2 agents, 2 processes," in _printed(_summary("lockstep", {"a/1": (10, 0), "a/2": (11, 0)}))


def test_the_cpu_share_counts_each_process_once_with_the_coordinator() -> None:
    s = _summary("realtime", {"a/1": (10, 0), "a/2": (10, 0), "a/3": (11, 0)})  # a/1 and a/2 share a shard host
    s["duration_s"], s["coordinator"] = 2.0, {"cpu_s": 0.5}
    for a, cpu in zip(s["agents"], (1.0, 1.0, 0.5), strict=True):
        a["host"], a["cpu_s"] = "h", cpu
    assert cpu_share(s, "h", 2) == (1.0 + 0.5 + 0.5) / (2.0 * 2)
    assert cpu_share(s, "elsewhere", 2) is None  # another host's cores are not known
    for a in s["agents"]:
        a["host"] = socket.gethostname()
    assert f"its agents and coordinator kept {cpu_share(s):.0%} of this machine's" in " ".join(_printed(s).split())
    s["agents"][2]["cpu_s"] = None  # never reported
    assert cpu_share(s) is None
