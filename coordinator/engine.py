"""The in-process engine: all N agents of a scenario as numpy arrays, no network (``--mode engine``).

It runs the very functions the agent processes run — `Family.step` on all rows at once, neighbour values of the
previous step — and hands every state, in the agents' own envelopes, straight to the recorder, so its
``run.mcap`` and ``summary.json`` have the same form as a distributed run's.
"""

from __future__ import annotations

import json
import os
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from gridswarm.coordinator.metadata import run_metadata, scenario_attachment
from gridswarm.coordinator.recorder import McapRecorder

from gridswarm.config import Scenario
from gridswarm.family import Population, body_of, family
from gridswarm.names import key
from gridswarm.timeline import step_refs
from gridswarm.wire import encode

StepHook = Callable[[int, np.ndarray], None]


def neighbour_inputs(fields: dict[str, np.ndarray], coupled: tuple[str, ...], n: int) -> dict[str, np.ndarray]:
    """Row i sees column j's published field: the engine's equivalent of the agents' neighbour tables."""
    return {f: np.broadcast_to(fields[f][None, :], (n, n)) for f in coupled}


def simulate(scenario: Scenario, on_step: StepHook | None = None) -> tuple[Population, np.ndarray]:
    """Run the scenario; returns the population and the state trajectory (steps+1, N, …)."""
    fam = family(scenario.run.family)
    pop = fam.population(scenario)
    dt, steps = scenario.run.dt, scenario.run.steps
    x = pop.x0.copy()
    traj = np.empty((steps + 1, *x.shape))
    traj[0] = x
    if on_step:
        on_step(0, x)
    for k in range(1, steps + 1):
        u = neighbour_inputs(fam.fields(x, pop.params), fam.coupled, pop.n)
        x = fam.step(x, u, pop.listens, step_refs(scenario, k), pop.params, (k - 1) * dt, dt)
        traj[k] = x
        if on_step:
            on_step(k, x)
    return pop, traj


def run_engine(scenario: Scenario, out: Path) -> dict[str, Any]:
    """Engine run writing ``out/run.mcap`` and ``out/summary.json``."""
    out.mkdir(parents=True, exist_ok=True)
    fam = family(scenario.run.family)
    pop = fam.population(scenario)
    run, dt = scenario.run.name, scenario.run.dt
    keys = [key(run, a, fam.channel) for a in pop.ids]
    degree = pop.listens.sum(axis=1)
    rec_conf = scenario.record
    t0 = time.perf_counter()
    with McapRecorder(
        out / "run.mcap", chunk_bytes=rec_conf.chunk_bytes, flush_s=rec_conf.flush_s,
        metadata=run_metadata(scenario), attachments=[scenario_attachment(scenario)],
    ) as rec:

        def record(k: int, x: np.ndarray) -> None:
            now = time.time_ns()
            for a, k_a, body in zip(pop.ids, keys, body_of(fam, x, pop.params), strict=True):
                rec.add(k_a, encode(fam.state_type.name, a, k, k * dt, body, t_pub=now), now)

        simulate(scenario, record)
        stats = rec.stats()
    wall = time.perf_counter() - t0
    steps = scenario.run.steps
    host, pid = socket.gethostname(), os.getpid()
    summary = {
        "run_id": run, "mode": "engine", "state": "done", "reason": "", "scenario": scenario.source,
        "family": scenario.run.family, "seed": scenario.run.seed, "dt": dt, "steps": steps, "sim_time_s": steps * dt,
        "duration_s": round(wall, 4),
        "agents": [
            {"id": a, "pid": pid, "host": host, "state": "done", "published": steps + 1,
             "received": int(degree[i]) * steps, "dropped": {}, "overruns": 0, "steps": steps}
            for i, a in enumerate(pop.ids)
        ],
        "coordinator": {"ticks": steps + 1, "published": 0, "dropped": {}},
        "recorder": {"recorded": stats.get("total", 0), "missing": {}, "end": "done",
                     "rejected": stats.get("rejected", {}), "bytes": stats.get("bytes", 0)},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
