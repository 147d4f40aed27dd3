"""The ch. 2 trace read back from a run's recording, with the communication cost the model never sees.

- the inverters' ``phys`` / ``cyber`` bodies by step (`gridswarm.agents.inverter.metrics.Trace`);
- communication cost per controller (messages and bytes on its cyber key) and the measured delay and loss of
  every link (the agents' own ``links`` reports; distributed runs only).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gridswarm.agents.inverter.metrics import Trace
from gridswarm.coordinator.record.reader import iter_messages


@dataclass(frozen=True)
class RecordedTrace(Trace):
    """A `Trace` with what the recording adds."""

    messages: dict[str, int] = field(default_factory=dict)  # cyber messages per inverter
    bytes: dict[str, int] = field(default_factory=dict)  # cyber payload bytes per inverter
    links: dict[tuple[str, str, str], dict[str, float]] = field(default_factory=dict)  # (channel, dst, src) → stats


def read_trace(mcap: Path) -> RecordedTrace:
    """One pass over the recording: inverter phys/cyber bodies by seq, the cyber cost, the last link reports."""
    rows: dict[tuple[str, str], dict[int, tuple[float, dict]]] = defaultdict(dict)
    messages: defaultdict[str, int] = defaultdict(int)
    size: defaultdict[str, int] = defaultdict(int)
    last_links: dict[tuple[str, str], dict] = {}
    for msg in iter_messages(mcap):
        env = msg.envelope
        if env is None:
            continue
        if env.type in ("inverter.phys", "inverter.cyber"):
            channel = env.type.split(".")[1]
            rows[(channel, env.src)].setdefault(env.seq, (env.t_sim, env.body))
            if channel == "cyber":
                messages[env.src] += 1
                size[env.src] += len(msg.raw)
        elif env.type == "agent.links":
            last_links[(env.body.get("channel", "?"), env.src)] = env.body
    ids = tuple(sorted({src for _, src in rows}, key=lambda a: int(a.split("/")[1])))
    seqs = sorted(set.intersection(*(set(by_seq) for by_seq in rows.values())))  # steps every agent has on record

    def column(channel: str, name: str) -> np.ndarray:
        return np.array([[rows[(channel, a)][s][1][name] for a in ids] for s in seqs], dtype=float)

    links = {}
    for (channel, dst), body in last_links.items():
        for i, src in enumerate(body["src"]):
            links[(channel, dst, src)] = {k: float(body[k][i]) for k in body if k not in ("src", "channel")}
    return RecordedTrace(
        ids=ids, t=np.array([rows[("phys", ids[0])][s][0] for s in seqs]),
        omega=column("phys", "omega"), power=column("phys", "P"), theta=column("phys", "theta"),
        omega_sec=column("cyber", "Omega"), gains=column("cyber", "c"),
        messages=dict(messages), bytes=dict(size), links=links,
    )
