"""The coordinator's restart decisions, in-process: checkpoints in, and which process to resume when, with what."""

from __future__ import annotations

import time

import numpy as np
import pytest
from support import SCENARIOS

from gridswarm import messages
from gridswarm.agents.kuramoto import STATE
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.utility.intake import Intake
from gridswarm.coordinator.utility.restarts import Restarts
from gridswarm.family import family
from gridswarm.names import key
from gridswarm.plan import ProcessPlan
from gridswarm.wire import encode

RUN = "unit"
IDS = [f"kuramoto/{i}" for i in range(1, 5)]
ANNOUNCEMENT = {"run_id": RUN, "mode": "lockstep", "epoch_ns": 0, "seed": 7, "dt": 0.01, "steps": 400, "speed": 1.0}


@pytest.fixture
def parts() -> tuple[Restarts, Intake]:
    scenario = load_scenario(SCENARIOS / "kuramoto.toml", ["kuramoto.n=4", "faults.on_agent_lost=restart",
                                                          "launch.exchange=mesh"])
    fam = family("kuramoto")
    pop = fam.population(scenario)
    plan = ProcessPlan.of(scenario, pop.ids)
    intake = Intake(pop.ids, fam.channels, plan.batches(), None)
    restarts = Restarts(scenario, fam, pop, plan, intake, "mesh")
    restarts.started(ANNOUNCEMENT)
    return restarts, intake


def step(intake: Intake, k: int, agents: list[str]) -> None:
    for j, a in enumerate(agents):
        body = {"phase": 0.1 * k + 0.01 * j, "omega": 1.0}
        intake.on_state(key(RUN, a, "state"), encode(STATE.name, a, k, k * 0.01, body), None)


def checkpoint(restarts: Restarts, sender: str, seq: int, x: list[float], ids: list[str] | None = None) -> None:
    body = {"ids": ids or [sender], "x": x}
    restarts.on_checkpoint(key(RUN, sender, "checkpoint"), encode(messages.CHECKPOINT.name, sender, seq, 0.0, body),
                           None)


def test_the_newest_checkpoint_of_its_own_process_is_kept(parts: tuple[Restarts, Intake]) -> None:
    restarts, intake = parts
    checkpoint(restarts, "kuramoto/2", 3, [0.5])
    checkpoint(restarts, "kuramoto/2", 2, [0.4])  # older
    checkpoint(restarts, "kuramoto/2", 4, [0.6], ids=["kuramoto/3"])  # for another process
    checkpoint(restarts, "kuramoto/2", 4, [0.6, 0.7])  # not its state's size
    assert intake.dropped() == {"src_mismatch": 1, "bad_body": 1}
    step(intake, 3, IDS)
    restarts.take("kuramoto/2", time.time_ns(), 4)
    restarts.on_ready("kuramoto/2")
    step(intake, 4, ["kuramoto/1", "kuramoto/3", "kuramoto/4"])
    (order,) = restarts.due_lockstep(4, {"K": 0.5})
    assert order.body["since"] == 3 and order.body["x"] == [0.5]


def test_a_process_is_resumed_once_ready_and_every_other_agent_did_step_k(parts: tuple[Restarts, Intake]) -> None:
    restarts, intake = parts
    step(intake, 3, IDS)
    restarts.ticked()  # tick 4 goes out: the values of step 3 are kept for the resume
    checkpoint(restarts, "kuramoto/2", 3, [0.5])
    t_loss = time.monotonic()
    assert restarts.take("kuramoto/2", time.time_ns(), 4) and not restarts.take("recorder/0", 0, 4)
    assert restarts.waits_until() >= t_loss + 30 + 20  # its join, then its first step
    step(intake, 4, ["kuramoto/1", "kuramoto/3"])
    assert restarts.due_lockstep(4, {"K": 0.5}) == []  # not ready
    restarts.on_ready("kuramoto/2")
    assert restarts.due_lockstep(4, {"K": 0.5}) == []  # kuramoto/4 has not done step 4
    step(intake, 4, ["kuramoto/4"])
    (order,) = restarts.due_lockstep(4, {"K": 0.5})
    body = order.body
    assert (order.process, order.k, body["ids"], body["k"], body["refs"], body["run"]) == (
        "kuramoto/2", 4, ["kuramoto/2"], 4, {"K": 0.5}, ANNOUNCEMENT)
    assert body["cols"] == [0, 2, 3] and body["fields"] == ["state.phase"]  # its in-neighbours (all-to-all)
    assert np.allclose(body["prev"], [0.3, 0.32, 0.33])  # step 3, as tick 4 found it
    assert np.allclose(body["now"], [0.4, 0.41, 0.40])  # step 4
    messages.RESUME.check(body)
    (resumed,) = restarts.summary()
    assert resumed["resumed_at_step"] == 4 and resumed["checkpoint_step"] == 3 and resumed["stale_steps"] == 0
    assert resumed["last_step"] == 3 and resumed["missed_steps"] == 0 and restarts.due_lockstep(4, {}) == []


def test_a_process_whose_states_come_again_was_only_away(parts: tuple[Restarts, Intake]) -> None:
    restarts, intake = parts
    step(intake, 3, IDS)
    restarts.take("kuramoto/2", time.time_ns(), 4)
    restarts.on_ready("kuramoto/2")
    step(intake, 4, IDS)  # its own step 4 too: the old process, frozen or cut off, is back
    assert restarts.due_lockstep(4, {}) == []
    (outage,) = restarts.outages()
    assert outage["id"] == "kuramoto/2" and restarts.summary() == [] and restarts.ended() == []


def test_a_process_not_back_by_the_end_is_lost(parts: tuple[Restarts, Intake]) -> None:
    restarts, intake = parts
    step(intake, 3, IDS)
    restarts.take("kuramoto/3", 99, 4)
    assert restarts.ended() == [(["kuramoto/3"], 99, 4)]
    (pending,) = restarts.summary()
    assert pending["resumed"] is False and "lost_mono" not in pending and "ready" not in pending
