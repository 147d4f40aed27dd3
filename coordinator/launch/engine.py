"""The in-process engine: all N agents of a scenario as numpy arrays, no network (``--mode engine``).

It runs the very functions the agent processes run — `Family.step` on all rows at once, neighbour values of the
previous step — and hands every state, in the agents' own envelopes, straight to the recorder, so its
``run.mcap`` and ``summary.json`` have the same form as a distributed run's.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gridswarm.config.scenario import Scenario
from gridswarm.coordinator.record.mcap_writer import McapRecorder
from gridswarm.coordinator.record.metadata import run_metadata, scenario_attachment
from gridswarm.coordinator.utility.summary import save_summary
from gridswarm.family import Family, Population, Published, bodies, family
from gridswarm.impair import EngineExchange, impairment
from gridswarm.names import key
from gridswarm.timeline import step_refs
from gridswarm.wire import encode

StepHook = Callable[[int, Published], None]


def neighbour_inputs(fam: Family, published: Published) -> dict[str, dict[str, np.ndarray]]:
    """Every agent's published coupled fields as (1, N) rows: what each agent's neighbour tables hold."""
    return {ch: {f: published[ch][f][None, :] for f in fields} for ch, fields in fam.coupled.items()}


def simulate(
    scenario: Scenario, on_step: StepHook | None = None, keep: bool = True
) -> tuple[Population, np.ndarray]:
    """Run the scenario; returns the population and the state trajectory (steps+1, N, …) — or, with
    ``keep=False`` (large N × long runs), only the initial and the final state (2, N, …)."""
    fam = family(scenario.run.family)
    pop = fam.population(scenario)
    utility = fam.utility(scenario, pop)
    dt, steps = scenario.run.dt, scenario.run.steps
    x = pop.x0.copy()
    traj = np.empty((steps + 1 if keep else 2, *x.shape))
    traj[0] = x
    published = fam.fields(x, pop.params)
    impair = impairment(scenario, fam, pop)
    exchanges = (
        {ch: EngineExchange(impair, ch, pop.listens[ch].dense(), fields)
         for ch, fields in fam.coupled.items() if fields}
        if impair is not None and impair.active else {}
    )
    mask_all = pop.dense_listens() if not exchanges else {}
    if on_step:
        on_step(0, published)
    for k in range(1, steps + 1):
        refs = step_refs(scenario, k)
        if utility is not None:
            latest = {ch: {f: v.astype(float) for f, v in fields.items()} for ch, fields in published.items()}
            refs = utility.refs(k, (k - 1) * dt, latest, refs)
        if exchanges:
            u, mask = {}, {}
            for ch, ex in exchanges.items():
                ex.push(k - 1, (k - 1) * dt, published[ch])
                u[ch], mask[ch] = ex.inputs(k)
        else:
            u, mask = neighbour_inputs(fam, published), mask_all
        x = fam.step(x, u, mask, refs, pop.params, pop.settings, (k - 1) * dt, dt)
        traj[k if keep else 1] = x
        published = fam.fields(x, pop.params)
        if on_step:
            on_step(k, published)
    return pop, traj


def run_engine(scenario: Scenario, out: Path, on_time: Callable[[float], None] | None = None) -> dict[str, Any]:
    """Engine run writing ``out/run.mcap`` and ``out/summary.json``; ``on_time`` is told each step's simulated
    time (s)."""
    out.mkdir(parents=True, exist_ok=True)
    fam = family(scenario.run.family)
    pop = fam.population(scenario)
    run, dt = scenario.run.name, scenario.run.dt
    keys = {ch: [key(run, a, ch) for a in pop.ids] for ch in fam.channels}
    degree = sum((a.degree() for a in pop.listens.values()), np.zeros(pop.n, dtype=int))
    rec_conf = scenario.record
    t0, cpu0 = time.perf_counter(), time.process_time()
    with McapRecorder(
        out / "run.mcap", chunk_bytes=rec_conf.chunk_bytes, flush_s=rec_conf.flush_s,
        metadata=run_metadata(scenario), attachments=[scenario_attachment(scenario)], encoding=rec_conf.encoding,
    ) as rec:

        def record(k: int, published: Published) -> None:
            now = time.time_ns()
            for ch, fields in published.items():
                type_ = fam.channels[ch].name
                for a, k_a, body in zip(pop.ids, keys[ch], bodies(fields), strict=True):
                    rec.add(k_a, encode(type_, a, k, k * dt, body, t_pub=now), now)
            if on_time is not None:
                on_time(k * dt)

        simulate(scenario, record)
        stats = rec.stats()
    wall, cpu_s = time.perf_counter() - t0, round(time.process_time() - cpu0, 4)  # the one process's, recording too
    steps = scenario.run.steps
    host, pid = socket.gethostname(), os.getpid()
    summary = {
        "run_id": run, "mode": "engine", "state": "done", "reason": "", "scenario": scenario.source,
        "family": scenario.run.family, "seed": scenario.run.seed, "dt": dt, "steps": steps, "sim_time_s": steps * dt,
        "duration_s": round(wall, 4),
        "agents": [
            {"id": a, "pid": pid, "host": host, "state": "done", "published": (steps + 1) * len(fam.channels),
             "received": int(degree[i]) * steps, "dropped": {}, "overruns": 0, "steps": steps,
             "cpu_s": cpu_s}
            for i, a in enumerate(pop.ids)
        ],
        "coordinator": {"ticks": steps + 1, "published": 0, "dropped": {}},
        "recorder": {"recorded": stats.get("total", 0), "missing": {}, "end": "done",
                     "rejected": stats.get("rejected", {}), "bytes": stats.get("bytes", 0)},
    }
    save_summary(out, summary)
    return summary
