"""The run's summary (``summary.json``): what the scenario asked for, how the run ended, every agent's closing
report, the lost, the outages and the restarts, and the coordinator's own counts. A pure function of what the
coordinator's parts hold at the end."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from gridswarm.config.scenario import Scenario
from gridswarm.coordinator.disk import write_or_fallback


def save_summary(out: Path, summary: Mapping[str, Any]) -> Path:
    """``out/summary.json``, whole or not at all, elsewhere if its disk is full (said on stderr; whoever reads
    it looks there too, `gridswarm.coordinator.disk.find`); returns where it is. Raises `DiskError` when no disk
    takes it."""
    with contextlib.suppress(OSError):
        out.mkdir(parents=True, exist_ok=True)
    return write_or_fallback(out / "summary.json", json.dumps(summary, indent=2), summary["run_id"])


def run_summary(scenario: Scenario, exchange: str, state: str, reason: str, *, agents: Sequence[str],
                reports: Mapping[str, Mapping[str, Any]], lost: Mapping[str, Mapping[str, int]],
                outages: Sequence[Mapping[str, Any]], restarts: Sequence[Mapping[str, Any]], ticks: int,
                published: int, dropped: Mapping[str, int], wall_s: float, cpu_s: float = 0.0) -> dict[str, Any]:
    """``reports``: agent → its closing report; ``lost``: participant → {"detected_ns", "step"}; ``outages``
    and ``restarts`` as `Losses` and `Restarts` keep them; ``ticks``: lockstep steps passed; ``published``: the
    coordinator's messages; ``dropped``: its rejected input by reason; ``wall_s``: from the start to the end;
    ``cpu_s``: the coordinator process's CPU seconds in that time."""
    rows = []
    for a in agents:
        st = reports.get(a, {})
        rows.append({
            "id": a, "pid": st.get("pid"), "host": st.get("host"),
            "state": st.get("state", "lost" if a in lost else "missing"),
            "published": st.get("published", 0), "received": st.get("received", 0),
            "dropped": st.get("dropped", {}), "overruns": st.get("overruns", 0), "steps": st.get("steps", 0),
            "links_unsent": st.get("links_unsent", 0), "intake_full": st.get("intake_full", 0),
            "cpu_s": st.get("cpu_s"),  # None: it never reported
        })
    run = scenario.run
    return {
        "run_id": run.name, "mode": scenario.mode, "exchange": exchange, "state": state, "reason": reason,
        "scenario": scenario.source, "family": run.family, "seed": run.seed, "dt": run.dt,
        "steps": run.steps, "sim_time_s": run.steps * run.dt, "duration_s": round(wall_s, 4),
        "agents": rows,
        "lost": [{"id": a, **v} for a, v in sorted(lost.items())],
        "outages": sorted(outages, key=lambda o: o["back_ns"]),  # the loss policy's and the restarts', in time
        "restarts": list(restarts),
        "coordinator": {"ticks": ticks, "published": published, "dropped": dict(dropped), "cpu_s": round(cpu_s, 4)},
    }
