"""Ch. 3 scenarios run as real agent processes over Zenoh: lockstep equals the engine exactly, the utility's
DelayC follows the demand step, its lost signal falls back to minimum load, and 1 000 TCLs run in two shard hosts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import SCENARIOS, gridswarm, summary

from gridswarm.agents.tcl import metrics as cm
from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.launch.engine import simulate
from gridswarm.coordinator.record.series import read_series
from gridswarm.family import family
from gridswarm.series import Series


def recorded(mcap: Path, scenario: Path, overrides: list[str] | None = None) -> Series:
    """Every TCL field of a run's recording, agents in population order."""
    fam = family("tcl")
    return read_series(mcap, fam, fam.population(load_scenario(scenario, overrides)))

pytestmark = pytest.mark.timeout(150)

FIELDS = ("T", "s", "phase", "f", "h")
FOLLOWING = SCENARIOS / "ch3_load_following.toml"


@pytest.fixture(scope="module")
def following(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The shipped load-following scenario (8 agents, 1080 steps, demand steps, signal lost) in lockstep and engine."""
    base = tmp_path_factory.mktemp("ch3")
    outs = {mode: base / mode for mode in ("lockstep", "engine")}
    for mode, out in outs.items():
        gridswarm("run", str(FOLLOWING), "--mode", mode, "--out", str(out))
    return outs


def test_lockstep_equals_the_engine_exactly(following: dict[str, Path]) -> None:
    for out in following.values():
        assert summary(out)["state"] == "done"
    lock, eng = (recorded(following[mode] / "run.mcap", FOLLOWING) for mode in ("lockstep", "engine"))
    assert np.array_equal(lock.t, eng.t) and len(lock.t) == 1081
    for field in FIELDS:
        assert lock("state", field).shape == (1081, 8)
        assert np.array_equal(lock("state", field), eng("state", field)), f"{field} differs between lockstep and engine"


def test_load_following_tracks_the_demand_and_falls_back(following: dict[str, Path]) -> None:
    """Peak of P_agg over one period, as a fraction of the synchronized peak: 1.0 → 0.5 → 0.75 → lost (→ 0.5)."""
    sc = load_scenario(FOLLOWING)
    pop = family("tcl").population(sc)
    s = recorded(following["lockstep"] / "run.mcap", FOLLOWING)("state", "s")
    power = pop.params["power"] * pop.params["eta"]
    p_agg = cm.aggregate(s, power)
    window = round(1 / float(np.mean(pop.params["omega"] / (2 * np.pi))) / sc.run.dt)
    peak = cm.window_measure(p_agg, window, "peak") / power.sum()
    k = lambda t: round(t / sc.run.dt)  # noqa: E731
    for start, end, demand in ((600, 1200, 1.0), (1800, 2700, 0.5), (3300, 4200, 0.75), (4800, 5400, 0.5)):
        got = peak[k(start) : k(end)]
        assert np.all(np.abs(got - demand) <= 1 / 8 + 1e-9), f"{start}–{end} s: peak {got.min():.3f}…{got.max():.3f}"
    assert peak[k(1800) : k(2700)].mean() == pytest.approx(0.5, abs=0.02)
    # phase shifts move the peak, not the mean: every segment draws N·P·mean(duty) on average
    mean = float((power * pop.params["duty"]).sum())
    for start, end in ((0, 1200), (1800, 2700), (3300, 4200)):
        assert p_agg[k(start) : k(end)].mean() == pytest.approx(mean, rel=0.06)


def test_thousand_tcls_in_two_shard_hosts_match_the_engine(tmp_path: Path) -> None:
    """1 000 agents (own ids and keys) in two processes sending one batch per step; same states as the engine."""
    out = tmp_path / "shards"
    overrides = ["run.duration=100", "launch.agents_per_process=500", "launch.batch=true"]
    args = [arg for o in overrides for arg in ("--set", o)]
    gridswarm("run", str(SCENARIOS / "ch3_averaging.toml"), "--mode", "lockstep", "--out", str(out), *args)
    result = summary(out)
    assert result["state"] == "done" and len(result["agents"]) == 1000
    assert len({a["pid"] for a in result["agents"]}) == 2
    series = recorded(out / "run.mcap", SCENARIOS / "ch3_averaging.toml", overrides)  # from the shards' batches
    assert len(series.ids) == 1000
    _, traj = simulate(load_scenario(SCENARIOS / "ch3_averaging.toml", overrides))
    assert np.array_equal(series("state", "s"), traj[:, :, 1])
    assert np.array_equal(series("state", "phase"), traj[:, :, 2])
