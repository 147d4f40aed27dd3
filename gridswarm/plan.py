"""The process plan of a run: which agents share a process, which come from a bridge, who may send batches.

One plan, read by every part that must agree on it — the launcher (whom to start), security (one transport
identity per process), the coordinator and the agents (whose batches to accept), the real network (one
namespace per process). Bridged agents (``launch.bridges``: a hardware bridge speaks for them) are taken out
first, in the bridge's own grouping; the rest are cut into shard hosts of ``launch.agents_per_process``
consecutive agents. Only shard hosts batch (``launch.batch``): a bridge publishes one message per agent.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from gridswarm.errors import ConfigError
from gridswarm.names import COORDINATOR, RECORDER

if TYPE_CHECKING:
    from gridswarm.config.scenario import Scenario


@dataclass(frozen=True)
class Process:
    """One agent process of the plan: the agents it carries, in population order; ``bridge`` is the index of
    its ``launch.bridges`` entry, None for a shard host (or a single agent)."""

    ids: tuple[str, ...]
    bridge: int | None = None

    @property
    def name(self) -> str:
        """Its name in logs and in the launcher: the first agent, ``+N`` for the others it carries."""
        return self.ids[0] if len(self.ids) == 1 else f"{self.ids[0]}+{len(self.ids) - 1}"


@dataclass(frozen=True)
class ProcessPlan:
    processes: tuple[Process, ...]
    batch: bool  # launch.batch: shard hosts of more than one agent publish one message per channel and step

    @classmethod
    def of(cls, scenario: Scenario, ids: Sequence[str] | None = None) -> ProcessPlan:
        """The plan of a scenario; ``ids`` (the population's, in order) when the caller has them already."""
        if ids is None:
            from gridswarm.family import family

            ids = family(scenario.run.family).population(scenario).ids
        return cls.from_ids(ids, scenario.launch.agents_per_process, [b.ids for b in scenario.launch.bridges],
                            scenario.launch.batch, scenario.source)

    @classmethod
    def from_ids(cls, ids: Sequence[str], per_process: int, bridges: Sequence[Sequence[str]] = (),
                 batch: bool = False, source: str = "<scenario>") -> ProcessPlan:
        known = set(ids)
        seen: set[str] = set()
        problems = []
        for n, bridge in enumerate(bridges):
            for a in bridge:
                if a not in known:
                    problems.append((f"launch.bridges[{n}].ids", f"{a!r} is not an agent of this scenario"))
                elif a in seen:
                    problems.append((f"launch.bridges[{n}].ids", f"{a!r} is already another bridge's"))
                seen.add(a)
        if problems:
            raise ConfigError(source, problems)
        bridged = [Process(tuple(b), n) for n, b in enumerate(bridges)]  # in the bridge's own order
        loose = [a for a in ids if a not in seen]
        hosts = [Process(tuple(loose[i : i + per_process])) for i in range(0, len(loose), per_process)]
        return cls(tuple(bridged + hosts), batch)

    def batches(self) -> dict[str, tuple[str, ...]]:
        """First agent → the agents a batch on that agent's key carries: every shard host that batches."""
        if not self.batch:
            return {}
        return {p.ids[0]: p.ids for p in self.processes if p.bridge is None and len(p.ids) > 1}

    def batches_of(self, ids: Sequence[str]) -> bool:
        """Whether the process carrying exactly ``ids`` publishes batches."""
        return tuple(ids) in self.batches().values()

    def agent_processes(self) -> tuple[Process, ...]:
        """The processes the launcher starts as ``gridswarm agent`` (bridges it starts by their own command)."""
        return tuple(p for p in self.processes if p.bridge is None)

    def login_groups(self) -> dict[str, list[str]]:
        """Transport identity → the participants it speaks for: a process logs in as its first agent, the
        coordinator and the recorder as themselves."""
        groups = {p.ids[0]: list(p.ids) for p in self.processes}
        return {**groups, COORDINATOR: [COORDINATOR], RECORDER: [RECORDER]}
