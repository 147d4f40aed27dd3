"""`gridswarm info`: agents, channels, counts, duration and scenario of a recording."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support import SCENARIOS, gridswarm, summary

from gridswarm.coordinator.launch.launcher import launch, resolve

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def engine_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("engine")
    launch(resolve(SCENARIOS / "kuramoto.toml", "engine", ["kuramoto.n=5"]), out)
    return out


def test_info_json_counts_agree_with_the_summary(engine_run: Path) -> None:
    data = json.loads(gridswarm("info", str(engine_run / "run.mcap"), "--json").stdout)
    s = summary(engine_run)
    assert data["messages"] == s["recorder"]["recorded"] and data["complete"]
    assert data["agents"] == {a["id"]: {"state": a["published"]} for a in s["agents"]}
    assert data["run"]["run_id"] == s["run_id"] and data["types"] == {"kuramoto.state": 5 * 401}
    assert data["duration_s"] > 0 and f'name = "{s["run_id"]}"' in data["scenario"]


def test_info_text_names_agents_and_channels(engine_run: Path) -> None:
    text = gridswarm("info", str(engine_run / "run.mcap")).stdout
    assert "agents:    5 (kuramoto: 5)" in text and "kuramoto/5" in text and "state" in text
