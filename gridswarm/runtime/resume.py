"""A respawned process's resume (``faults.on_agent_lost = "restart"``; the coordinator's side is
`gridswarm.coordinator.utility.restarts`).

Every process checkpoints its full state rows every ``faults.checkpoint_every`` steps, before its states of the
step, so a checkpoint that reached the coordinator is never older than the states that did. A respawned process
does not know it is one: it joins like any other, and the coordinator's `coord.resume` — instead of the run
announcement, which went out long ago — tells it where it is. `parse_resume` turns that message into a `Resume`
(or rejects it); the agent then takes its state from the checkpoint and its first inputs from the values the
resume carries, and steps on from the resumed step k:

* checkpoint of step k−1: it computes step k as it would have;
* checkpoint of step k (it was lost between its checkpoint and its states): it publishes that state as step k;
* older (``checkpoint_every`` > 1, or real time): it takes the checkpoint for the state of step k−1 — the steps in
  between are lost, and the coordinator's summary counts them.

Both clocks count from step 0, so a resumed process skips the steps before its first one: a lockstep clock gets
a placeholder tick for each (pushed at once, never computed), a real-time clock yields them without waiting. The
lockstep resume also carries tick k's references and is itself that tick: Zenoh runs the callbacks of different
subscribers on different threads, so the coordinator's repeated tick k may well be handled before the resume.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from gridswarm import messages
from gridswarm.runtime.clock import LockstepClock, Tick
from gridswarm.wire import Drop, Rejected

Inputs = tuple[dict[str, dict[str, np.ndarray]], dict[str, np.ndarray]]  # (u, mask), as a step takes them
Published = Mapping[str, Mapping[str, np.ndarray]]  # channel → field → the process's own (rows,) values


class Listening(Protocol):
    """What the inputs of one channel need of its neighbour table: the coupled fields and who listens to whom."""

    fields: list[str]
    listens: np.ndarray  # (rows, N) bool


@dataclass(frozen=True, eq=False)
class StepValues:
    """Every carried agent's coupled fields at one step: ``"channel.field"`` → (N,) values, zero outside the
    carried columns. ``own``: the process's own columns come from its state (the coordinator holds its lost
    predecessor's)."""

    values: Mapping[str, np.ndarray]
    own: bool


@dataclass(frozen=True, eq=False)
class Resume:
    ids: tuple[str, ...]
    k: int  # the next step the process publishes (lockstep: the step the barrier waits for)
    since: int  # the step of the checkpoint
    x: np.ndarray  # the checkpointed state rows, in the process's shape
    refs: dict[str, float]  # the references in force at step k (lockstep: tick k's)
    run: dict[str, Any]  # the run announcement the process missed
    heard: np.ndarray  # (N,) bool: the columns the values carry (the process's in-neighbours)
    values_by_step: Mapping[int, StepValues]  # the inputs the resume brings, by the step they are of

    @property
    def first(self) -> int:
        """The first step the process computes: k, or k + 1 when the checkpoint is of step k itself."""
        return self.k + 1 if self.since >= self.k else self.k

    def lockstep_clock(self, steps: int, timeout_s: float) -> LockstepClock:
        """A lockstep clock already past the steps before `first` (placeholder ticks, never computed) and, when
        the process computes step k, holding tick k itself — the repeated tick k is then a duplicate, wherever it
        lands."""
        clock = LockstepClock(steps, timeout_s)
        for j in range(self.first):
            clock.push(Tick(j))
        if self.first == self.k:
            clock.push(Tick(self.k, self.refs))
        return clock

    def inputs(self, k: int, tables: Mapping[str, Listening], rows: Sequence[int],
               own: Callable[[], Published]) -> Inputs | None:
        """The inputs of step k, when the resume carries the values of step k−1 (else None). ``rows``: the
        process's columns; ``own()``: its own published fields now."""
        step = self.values_by_step.get(k - 1)
        if step is None:
            return None
        heard = self.heard.copy()
        mine = own() if step.own else {}
        u: dict[str, dict[str, np.ndarray]] = {}
        mask: dict[str, np.ndarray] = {}
        for ch, table in tables.items():
            u[ch] = {}
            for f in table.fields:
                row = step.values[f"{ch}.{f}"].copy()
                if step.own:
                    row[rows] = mine[ch][f]
                u[ch][f] = row[None, :]
            if step.own:
                heard[rows] = True
            mask[ch] = table.listens & heard[None, :]
        return u, mask


def parse_resume(body: dict[str, Any], *, state_shape: tuple[int, ...], n_agents: int, fields: Sequence[str],
                 steps: int, lockstep: bool) -> Resume:
    """A `coord.resume` body (its type already checked) for a process whose state has ``state_shape``, in a run of
    ``n_agents`` and ``steps`` steps whose coupled fields are ``fields`` (``"channel.field"``); raises `Rejected`
    for a body that does not fit."""
    messages.RUN.check(body["run"])
    size = math.prod(state_shape)
    if len(body["x"]) != size:
        raise Rejected(Drop.BODY, f"resume x has {len(body['x'])} values, the process's state {size}")
    k, since, cols, names = body["k"], body["since"], body["cols"], body["fields"]
    if k > steps + 1 or since > k:
        raise Rejected(Drop.RANGE, f"resume at step {k} from a checkpoint of step {since} in a run of {steps}")
    if any(j >= n_agents for j in cols):
        raise Rejected(Drop.RANGE, "resume column outside the population")
    if names != list(fields):
        raise Rejected(Drop.BODY, f"resume fields {names} are not this family's coupled fields")
    heard = np.zeros(n_agents, dtype=bool)
    heard[cols] = True
    by_step = {}
    for name, step, own in (("prev", k - 1, False), ("now", k if lockstep else k - 1, True)):
        flat = body.get(name)
        if flat is None:
            continue
        if len(flat) != len(names) * len(cols):
            raise Rejected(Drop.BODY, f"resume {name}: {len(flat)} values for {len(names)} × {len(cols)}")
        values = {}
        for i, f in enumerate(names):
            values[f] = np.zeros(n_agents)
            values[f][cols] = flat[i * len(cols) : (i + 1) * len(cols)]
        by_step[step] = StepValues(values, own)
    return Resume(tuple(body["ids"]), k, since, np.asarray(body["x"], dtype=np.float64).reshape(state_shape),
                  dict(body["refs"]), body["run"], heard, by_step)
