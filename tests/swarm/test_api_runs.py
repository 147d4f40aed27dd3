"""The Python API with real processes: a lockstep run of agent processes over Zenoh, read back with
`Run.series`, equals the in-process engine bit for bit; and importing the agent runtime leaves the API's heavy
parts (launcher, pandas, matplotlib) unimported, so agent start-up does not pay for them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

import gridswarm
from gridswarm.coordinator.launch.engine import simulate


def test_lockstep_series_equal_the_engine_bit_for_bit(tmp_path: Path) -> None:
    scenario = gridswarm.Scenario.load("kuramoto").with_({"kuramoto.n": 5, "run.duration": 1.5})
    run = gridswarm.run(scenario, mode="lockstep", out=tmp_path / "k", progress_display="none")
    assert run.summary["mode"] == "lockstep" and len({a["pid"] for a in run.summary["agents"]}) == 5
    published: dict[str, list[np.ndarray]] = {"phase": [], "omega": []}

    def keep(_k: int, fields: dict) -> None:
        for name, rows in published.items():
            rows.append(fields["state"][name])

    simulate(run.scenario.model, on_step=keep)  # the engine on the very scenario the swarm ran
    for name, rows in published.items():
        recorded = run.series("kuramoto", name)
        assert recorded.values.shape == (len(rows), 5)
        assert np.array_equal(recorded.values, np.stack(rows)), name  # bit for bit: max |diff| = 0
    engine = gridswarm.run(run.scenario, mode="engine", out=tmp_path / "e", progress_display="none")
    assert np.array_equal(engine.series("kuramoto", "phase").values, run.series("kuramoto", "phase").values)
    assert run.metrics() == engine.metrics()
    links = run.links()
    assert len(links) == 5 * 4 and (links["lost"] == 0).all()  # all-to-all: every agent hears the other four
    assert (run.drops().to_numpy() == 0).all()


def test_agent_start_up_imports_none_of_the_api() -> None:
    probe = ("import json, sys, gridswarm.runtime.agent, gridswarm.coordinator.cli; print(json.dumps({m: m in "
             "sys.modules for m in ['gridswarm.api.runs', 'gridswarm.coordinator.launch.launcher', 'pandas', "
             "'matplotlib', 'tqdm']}))")
    loaded = json.loads(subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True,
                                       timeout=60).stdout)
    assert not any(loaded.values()), loaded
