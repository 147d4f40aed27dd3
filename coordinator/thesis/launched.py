"""Runs of shipped scenarios through the real launcher, for every chapter's ``--runner``: several at once (each
its own swarm of agent processes, its own run id and rendezvous), read back from their recordings, and set beside
the engine's run of the same scenario."""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gridswarm import scenarios
from gridswarm.config.scenario import Scenario
from gridswarm.coordinator.launch.engine import simulate
from gridswarm.coordinator.launch.launcher import launch, resolve
from gridswarm.coordinator.record.series import read_series
from gridswarm.family import Population, family
from gridswarm.series import Series

# Swarms at once: a small lockstep swarm spends most of its start-up waiting for discovery, so a few overlap well
# on two cores; more would only slow each other's steps.
PARALLEL = 3


@dataclass(frozen=True)
class Launched:
    """One scenario run by the launcher in ``mode``, with its population and its recorded series."""

    scenario: Scenario
    population: Population
    series: Series
    out: Path


Job = tuple[str, list[str], Path]  # (shipped scenario stem, overrides, output folder)


def launch_all(jobs: Sequence[Job], mode: str, workers: int = PARALLEL) -> list[tuple[Scenario, dict]]:
    """Run each job in ``mode`` through the launcher — lockstep up to ``workers`` at once; the engine (one process
    already) and real time (whose swarms would steal each other's deadlines) one after the other — and return each
    resolved scenario with its summary."""

    def one(job: Job) -> tuple[Scenario, dict]:
        name, overrides, out = job
        scenario = resolve(scenarios.path(name), mode, overrides)  # type: ignore[arg-type]
        return scenario, launch(scenario, out)

    if mode != "lockstep" or len(jobs) <= 1:
        return [one(j) for j in jobs]
    with ThreadPoolExecutor(min(workers, len(jobs))) as pool:
        return list(pool.map(one, jobs))


def run_all(jobs: Sequence[Job], mode: str, workers: int = PARALLEL) -> list[Launched]:
    """`launch_all`, each recording read back as the family's `Series`."""
    done = []
    for (scenario, _), (_, _, out) in zip(launch_all(jobs, mode, workers), jobs, strict=True):
        fam = family(scenario.run.family)
        pop = fam.population(scenario)
        done.append(Launched(scenario, pop, read_series(out / "run.mcap", fam, pop, scenario), out))
    return done


def engine_difference(run: Launched) -> tuple[float, int]:
    """max |recorded − engine| over every field the run recorded, the engine running the same resolved scenario in
    process; and the number of steps compared."""
    fam = family(run.scenario.run.family)
    pop, traj = simulate(run.scenario)
    k = min(len(traj), len(run.series.t))
    worst = 0.0
    for channel, fields in run.series.values.items():
        for name, recorded in fields.items():
            engine = np.stack([fam.fields(traj[i], pop.params)[channel][name] for i in range(k)])
            worst = max(worst, float(np.max(np.abs(recorded[:k] - engine))))
    return worst, k
