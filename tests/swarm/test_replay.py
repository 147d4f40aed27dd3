"""Replay into Rerun: the .rrd holds exactly the values and simulated times the MCAP holds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support import SCENARIOS, gridswarm

from gridswarm.coordinator.launch.launcher import launch, resolve
from gridswarm.coordinator.record.reader import iter_messages, trajectories
from gridswarm.coordinator.replay.play import replay_to_rerun, window
from gridswarm.coordinator.view.rerun_sink import Target, read_rrd

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def engine_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("engine")
    launch(resolve(SCENARIOS / "kuramoto.toml", "engine", ["kuramoto.n=12"]), out)
    return out / "run.mcap"


def test_replayed_rrd_holds_the_mcap_values(engine_run: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "replay.rrd"
    stats = replay_to_rerun(engine_run, Target(save=rrd))
    assert stats["messages"] == sum(1 for _ in iter_messages(engine_run))
    got = read_rrd(rrd)
    for name in ("phase", "omega"):
        recorded = trajectories(engine_run, "kuramoto.state", name)
        for agent in ("kuramoto/1", "kuramoto/6", "kuramoto/12"):
            t, v = got.series[f"/{agent}/state/{name}"]
            assert np.array_equal(v, recorded[agent].value)  # bit for bit
            assert np.allclose(t, recorded[agent].t_sim, atol=1e-9)  # sim_time is a ns duration in Rerun
    assert stats["scalars"] >= 2 * 12 * 401  # two fields per state message, plus the swarm series


def test_replay_window_and_key_filter_reach_the_rrd(engine_run: Path, tmp_path: Path) -> None:
    rrd = tmp_path / "one.rrd"
    run_id = next(iter_messages(engine_run)).topic.split("/")[1]
    replay_to_rerun(engine_run, Target(save=rrd), window(engine_run, keys=f"gs/{run_id}/kuramoto/3/**"))
    got = read_rrd(rrd)
    assert {e for e in got.series if e.startswith("/kuramoto/")} == {"/kuramoto/3/state/phase",
                                                                       "/kuramoto/3/state/omega"}


def test_replay_cli_saves_an_rrd(engine_run: Path, tmp_path: Path) -> None:
    out = json.loads(gridswarm("replay", str(engine_run), "--save", str(tmp_path / "cli.rrd")).stdout)
    assert out["messages"] == 12 * 401 and (tmp_path / "cli.rrd").stat().st_size > 0
    assert "/swarm/kuramoto/phase/order_parameter" in read_rrd(tmp_path / "cli.rrd").series


def test_a_truncated_recording_replays_up_to_its_last_whole_chunk(engine_run: Path, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = engine_run.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])  # as a killed recorder leaves it: no summary, a torn tail
    readable = sum(1 for _ in iter_messages(cut))
    stats = replay_to_rerun(cut, Target(save=tmp_path / "cut.rrd"))
    assert 0 < stats["messages"] == readable < 12 * 401
