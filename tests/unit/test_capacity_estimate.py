"""The launcher's estimate of what a swarm asks of the machine, against the budget (no process is started)."""

from __future__ import annotations

from support import SCENARIOS

from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.launch.capacity import BUDGET, Load, problems

KURAMOTO = SCENARIOS / "kuramoto.toml"
MACHINE = {"n_cores": 2, "memory_mb": 20_000.0}


def _load(*sets: str) -> tuple[Load, list[str]]:
    scenario = load_scenario(KURAMOTO, list(sets))
    load = Load.of(scenario)
    return load, problems(scenario, load, BUDGET, **MACHINE)


def test_realtime_deliveries_count_every_receiver_of_every_message() -> None:
    # 16 one-agent processes hear all 16 states, and the coordinator and the recorder do too: 16 × 18 a step
    load, found = _load("kuramoto.n=16", "run.mode=realtime")
    assert (load.processes, load.deliveries_per_step, load.steps_per_s) == (16, 16 * 18, 100.0)
    assert found == []  # it ends (half its steps late): within the budget
    slower, _ = _load("kuramoto.n=16", "run.mode=realtime", "run.dt=0.05", "record.enabled=false")
    assert slower.deliveries_per_s == 16 * 17 * 20


def test_shard_hosts_that_batch_send_one_message_per_step() -> None:
    load, found = _load("kuramoto.n=64", "run.mode=realtime", "launch.agents_per_process=16", "launch.batch=true")
    assert (load.processes, load.deliveries_per_step) == (4, 4 * 6) and found == []


def test_what_exceeds_the_budget_is_named_with_its_numbers() -> None:
    _, found = _load("kuramoto.n=64", "run.mode=realtime")
    (rate,) = [p for p in found if "deliveries/s" in p]
    assert "422,400 deliveries/s" in rate and "32,000/s" in rate
    _, found = _load("kuramoto.n=200")
    assert [p.split(" ")[3] for p in found] == ["need", "take"]  # memory (20 GB) and the join (≈ 880 s)
    assert _load("kuramoto.n=200", "timing.join_timeout_s=600")[1][0].endswith("is the limit")  # memory remains


def test_the_join_of_one_agent_processes_bounds_their_count() -> None:
    assert _load("kuramoto.n=48")[1] == []
    (join,) = _load("kuramoto.n=64")[1]  # 64 did not join within 30 s here
    assert join.startswith("64 agent processes take ≈ 29 s to join") and "timing.join_timeout_s = 30 s" in join
    assert _load("kuramoto.n=64", "timing.join_timeout_s=60")[1] == []
