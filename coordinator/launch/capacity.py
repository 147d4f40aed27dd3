"""Whether a swarm fits this machine: an estimate from the process plan and the scenario, against a budget.

A swarm too large for the machine does not fail slowly (real-time agents falling minutes behind, a join that
never completes): the launcher refuses it up front with one line naming the numbers and what to change —
mostly shard hosts (``launch.agents_per_process`` with ``launch.batch``), which carry many agents in one
process and one message per step. ``launch.over_capacity = "run"`` runs it anyway; the coordinator then stops a
real-time run that falls behind (``timing.max_lag_s``) and a join that fails still ends with a summary.

The budget is one table, `BUDGET`, measured on the 2-core development machine with the commands beside each
figure (docs/scale.md); a faster runtime re-measures it there.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from gridswarm.config.scenario import Scenario
from gridswarm.coordinator.outputs import REFUSED
from gridswarm.coordinator.utility.summary import save_summary
from gridswarm.errors import UsageError
from gridswarm.family import family
from gridswarm.plan import ProcessPlan


@dataclass(frozen=True)
class Budget:
    """What one core of this machine carries; docs/scale.md gives the measurements."""

    join_s: float  # the join of `join_processes` one-agent processes (start to every ready token), wall s
    join_processes: int
    rss_mb: float  # resident memory of one agent process
    memory_share: float  # of the memory available before the run, at most this share for the swarm
    deliveries_per_core_s: float  # real time: messages delivered per second and core at which a run still ends


BUDGET = Budget(join_s=3.6, join_processes=32, rss_mb=100.0, memory_share=0.6, deliveries_per_core_s=16_000.0)


@dataclass(frozen=True)
class Load:
    """What a run asks of the machine."""

    agents: int
    processes: int  # agent processes the launcher starts here
    deliveries_per_step: int  # real time: messages handed to subscribers per step (every process's share)
    steps_per_s: float  # real time: steps due per wall second

    @classmethod
    def of(cls, scenario: Scenario) -> Load:
        pop = family(scenario.run.family).population(scenario)
        plan = ProcessPlan.of(scenario, pop.ids)
        hosts = plan.agent_processes()
        batching = set(plan.batches())
        # every process carrying agents subscribes to each coupled channel of every agent (a wildcard), and
        # the coordinator and the recorder to every channel; a batching shard host sends one message for all
        messages = sum(1 if p.ids[0] in batching else len(p.ids) for p in plan.processes)
        fam = family(scenario.run.family)
        receivers = {ch: (len(plan.processes) if fields else 0) + 1 + scenario.record.enabled
                     for ch, fields in ((c, fam.coupled.get(c)) for c in fam.channels)}
        run = scenario.run
        return cls(pop.n, len(hosts), messages * sum(receivers.values()), run.speed / run.dt)

    @property
    def deliveries_per_s(self) -> float:
        return self.deliveries_per_step * self.steps_per_s


def cores() -> int:
    return len(os.sched_getaffinity(0))


def available_mb(meminfo: Path = Path("/proc/meminfo")) -> float:
    """MemAvailable of the kernel, MB."""
    for line in meminfo.read_text().splitlines():
        if line.startswith("MemAvailable:"):
            return int(line.split()[1]) / 1024
    raise OSError(f"{meminfo} has no MemAvailable line")


class OverCapacityError(UsageError):
    """The swarm does not fit this machine: one line with the numbers, the shard-host hint and the override."""

    def __init__(self, problems: list[str], agents: int, n_cores: int) -> None:
        self.problems = problems
        per_host = math.ceil(agents / (2 * n_cores))  # two shard hosts a core: 4 here ran N = 200 in 8 s
        self.hint = f"use shard hosts (--set launch.agents_per_process={per_host} --set launch.batch=true)"
        super().__init__(f"this machine cannot carry the swarm: {'; '.join(problems)}; {self.hint} or fewer "
                         "agents, or --set launch.over_capacity=run to run it anyway")

    def warning(self) -> str:
        """The same finding for a run that goes ahead (``launch.over_capacity = "run"``)."""
        return (f"warning: this machine cannot carry the swarm: {'; '.join(self.problems)}; running it anyway "
                f"(launch.over_capacity = \"run\") — else {self.hint}")


def problems(scenario: Scenario, load: Load, budget: Budget = BUDGET, n_cores: int | None = None,
             memory_mb: float | None = None) -> list[str]:
    """What of ``load`` exceeds ``budget`` on a machine of ``n_cores`` with ``memory_mb`` available."""
    n_cores = cores() if n_cores is None else n_cores
    memory_mb = available_mb() if memory_mb is None else memory_mb
    out = []
    need_mb = (load.processes + 2) * budget.rss_mb  # with the coordinator and the recorder
    if need_mb > budget.memory_share * memory_mb:
        out.append(f"{load.processes} agent processes need ≈ {need_mb / 1024:.1f} GB, "
                   f"{budget.memory_share:.0%} of the {memory_mb / 1024:.1f} GB available is the limit")
    # every peer links to every other and hears each one's tokens — one alive and one ready token per process,
    # however many agents it carries (gridswarm.participants), so processes are the whole of it — all starting
    # at once: measured, the join grows as the processes cubed (32 in 3.6 s; 64 not in 30 s)
    join_s = budget.join_s * (load.processes / budget.join_processes) ** 3 * 2 / n_cores
    join_timeout = scenario.timing.join_timeout_s
    if join_s > join_timeout / 2:  # half: the others on the machine
        out.append(f"{load.processes} agent processes take ≈ {join_s:.0f} s to join on {n_cores} cores, more than "
                   f"half of timing.join_timeout_s = {join_timeout:g} s")
    if scenario.mode == "realtime":
        rate, limit = load.deliveries_per_s, budget.deliveries_per_core_s * n_cores
        if rate > limit:
            out.append(f"real time needs ≈ {rate:,.0f} deliveries/s ({load.deliveries_per_step:,} a step × "
                       f"{load.steps_per_s:g} steps/s), {n_cores} cores carry ≈ {limit:,.0f}/s")
    return out


def check(scenario: Scenario, out: Path) -> None:
    """Refuse (`OverCapacityError`) a process swarm the machine cannot carry, unless the scenario says to run it
    (then the same line is a warning on stderr). A refusal leaves ``out/summary.json`` saying so (state
    "refused", the estimate), which does not make the folder a run's (`gridswarm.coordinator.outputs`)."""
    if scenario.mode == "engine":
        return
    load = Load.of(scenario)
    if not (found := problems(scenario, load)):
        return
    error = OverCapacityError(found, load.agents, cores())
    if scenario.launch.over_capacity == "run":
        print(error.warning(), file=sys.stderr, flush=True)
        return
    save_summary(out, {"run_id": scenario.run.name, "mode": scenario.mode, "state": REFUSED, "reason": str(error),
                       "capacity": {**asdict(load), "deliveries_per_s": round(load.deliveries_per_s),
                                    "problems": found, "budget": asdict(BUDGET), "cores": cores()}})
    raise error
