"""`gridswarm report`: metrics from the recording alone reproduce what the run computed in memory."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support import SCENARIOS, gridswarm, summary

from gridswarm.circular import order_parameter
from gridswarm.coordinator.launch.engine import simulate
from gridswarm.coordinator.launch.launcher import launch, resolve
from gridswarm.coordinator.report.metrics import lock_time, metrics, read_recording

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def engine_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    out = tmp_path_factory.mktemp("engine")
    scenario = resolve(SCENARIOS / "kuramoto.toml", "engine", None)
    launch(scenario, out)
    _, traj = simulate(scenario)  # the same run, in memory: what the recording must give back
    return out, traj


def test_order_parameter_from_the_recording_equals_the_simulated_one(engine_run: tuple[Path, np.ndarray]) -> None:
    out, traj = engine_run
    rec = read_recording(out / "run.mcap")
    phase = rec.fields[("kuramoto", "state", "phase")]
    assert phase.values.shape == traj.shape
    assert np.array_equal(order_parameter(phase.values), [order_parameter(row) for row in traj])
    m = metrics(rec)["fields"]["kuramoto.state.phase"]["order_parameter"]
    assert m["final"] == order_parameter(traj[-1]) > 0.99
    r = np.array([order_parameter(row) for row in traj])
    assert m["lock_time_s"] == lock_time(phase.t_sim, r, 0.0) and 2.0 < m["lock_time_s"] < 4.0  # K rises at 2 s


def test_per_agent_counts_match_the_summary(engine_run: tuple[Path, np.ndarray]) -> None:
    out, _ = engine_run
    m = metrics(read_recording(out / "run.mcap"))
    assert {a["id"]: a["published"] for a in m["agents"]} == {a["id"]: a["published"]
                                                               for a in summary(out)["agents"]}
    assert m["run"]["recorded_messages"] == summary(out)["recorder"]["recorded"]


def test_report_cli_writes_markdown_plots_and_json(engine_run: tuple[Path, np.ndarray], tmp_path: Path) -> None:
    out, _ = engine_run
    printed = json.loads(gridswarm("report", str(out / "run.mcap"), "--out", str(tmp_path), "--json").stdout)
    assert printed == json.loads((tmp_path / "report.json").read_text())
    md = (tmp_path / "report.md").read_text()
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert "kuramoto_phase_order_parameter.png" in pngs and "kuramoto_phase_circle.png" in pngs
    assert all(f"]({p})" in md for p in pngs) and "| kuramoto/8 |" in md
    assert all((tmp_path / p).stat().st_size > 5000 for p in pngs)  # drawn, not empty
