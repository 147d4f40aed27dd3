"""A respawned process's resume as a pure parse: a `coord.resume` body → `Resume`, or `Rejected`."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from gridswarm import messages
from gridswarm.runtime.clock import Tick
from gridswarm.runtime.resume import parse_resume
from gridswarm.wire import Rejected

RUN = {"run_id": "unit", "mode": "lockstep", "epoch_ns": 0, "seed": 7, "dt": 0.01, "steps": 400, "speed": 1.0}
GOOD = {"ids": ["kuramoto/2"], "k": 4, "since": 3, "x": [0.5], "refs": {"K": 0.5}, "cols": [0, 2, 3],
        "fields": ["state.phase"], "prev": [0.3, 0.32, 0.33], "now": [0.4, 0.41, 0.42], "run": RUN}
SHAPE = {"state_shape": (1,), "n_agents": 4, "fields": ["state.phase"], "steps": 400}


@dataclass
class Table:
    fields: list[str]
    listens: np.ndarray


TABLES = {"state": Table(["phase"], np.array([[True, False, True, True]]))}  # kuramoto/2 hears 1, 3, 4


def drain(clock) -> list[Tick]:
    ticks = []
    while (tick := clock.try_get()) is not None:
        ticks.append(tick)
    return ticks


def test_a_lockstep_resume_from_the_step_before() -> None:
    messages.RESUME.check(GOOD)
    resume = parse_resume(GOOD, **SHAPE, lockstep=True)
    assert (resume.ids, resume.k, resume.since, resume.first, resume.refs) == (("kuramoto/2",), 4, 3, 4, {"K": 0.5})
    assert resume.x.tolist() == [0.5] and resume.run == RUN
    assert drain(resume.lockstep_clock(400, 1.0)) == [Tick(0), Tick(1), Tick(2), Tick(3), Tick(4, {"K": 0.5})]
    own = {"state": {"phase": np.array([0.9])}}
    u, mask = resume.inputs(4, TABLES, [1], lambda: own)  # step 4 from the values of step 3
    assert u["state"]["phase"].tolist() == [[0.3, 0.0, 0.32, 0.33]]
    assert mask["state"].tolist() == [[True, False, True, True]]
    u, mask = resume.inputs(5, TABLES, [1], lambda: own)  # step 5 from step 4: its own column from its state
    assert u["state"]["phase"].tolist() == [[0.4, 0.9, 0.41, 0.42]]
    assert resume.inputs(6, TABLES, [1], lambda: own) is None  # from then on, its neighbours'


def test_a_checkpoint_of_step_k_itself_is_published_not_computed() -> None:
    resume = parse_resume({**GOOD, "since": 4}, **SHAPE, lockstep=True)
    assert resume.first == 5 and drain(resume.lockstep_clock(400, 1.0)) == [Tick(j) for j in range(5)]


def test_a_realtime_resume_takes_the_newest_values_for_the_step_before() -> None:
    body = {k: v for k, v in GOOD.items() if k != "prev"} | {"k": 50, "since": 20}
    resume = parse_resume(body, **SHAPE, lockstep=False)
    assert resume.first == 50 and set(resume.values_by_step) == {49}
    u, _ = resume.inputs(50, TABLES, [1], lambda: {"state": {"phase": np.array([0.9])}})
    assert u["state"]["phase"].tolist() == [[0.4, 0.9, 0.41, 0.42]]


@pytest.mark.parametrize(("change", "says"), [
    ({"x": [0.5, 0.6]}, "resume x has 2 values"),
    ({"cols": [0, 2, 4]}, "column outside the population"),
    ({"fields": ["state.omega"]}, "not this family's coupled fields"),
    ({"prev": [0.3, 0.32]}, "resume prev: 2 values for 1 × 3"),
    ({"now": []}, "resume now: 0 values"),
    ({"run": {"run_id": "unit"}}, "missing field"),
    ({"since": 5}, "from a checkpoint of step 5"),
    ({"k": 10**9}, "resume at step 1000000000"),  # it would push a placeholder tick per step
])
def test_a_body_that_does_not_fit_the_process_is_rejected(change: dict, says: str) -> None:
    with pytest.raises(Rejected, match=says):
        parse_resume({**GOOD, **change}, **SHAPE, lockstep=True)
