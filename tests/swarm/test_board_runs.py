"""The state board in real runs: board and mesh both equal the engine, and only board ticks carry the step."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import SCENARIOS, gridswarm, summary

from gridswarm.coordinator.record.reader import iter_messages, trajectories

pytestmark = pytest.mark.timeout(180)

SETS = ["kuramoto.n=5", "run.duration=1.5", "run.seed=3"]


def _phases(out: Path) -> np.ndarray:
    tr = trajectories(out / "run.mcap", "kuramoto.state", "phase")
    return np.stack([tr[a].value for a in sorted(tr)], axis=1)


@pytest.fixture(scope="module")
def kuramoto() -> Path:
    return SCENARIOS / "kuramoto.toml"


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory, kuramoto: Path) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("board")
    outs = {}
    for name, mode, exchange in (("engine", "engine", "auto"), ("mesh", "lockstep", "mesh"),
                                 ("board", "lockstep", "board")):
        outs[name] = base / name
        sets = [x for s in [*SETS, f"launch.exchange={exchange}"] for x in ("--set", s)]
        gridswarm("run", str(kuramoto), "--mode", mode, *sets, "--out", str(outs[name]))
    return outs


def test_board_and_mesh_both_equal_the_engine_bit_for_bit(runs: dict[str, Path]) -> None:
    engine = _phases(runs["engine"])
    assert engine.shape == (151, 5)
    for name in ("mesh", "board"):
        assert summary(runs[name])["exchange"] == name
        assert np.array_equal(_phases(runs[name]), engine), name


def test_only_board_ticks_carry_every_agents_step_before(runs: dict[str, Path]) -> None:
    def ticks(out: Path) -> list:
        return [m.envelope.body for m in iter_messages(out / "run.mcap", topics="gs/*/coord/tick")]

    assert not any("board" in t for t in ticks(runs["mesh"]))
    board_ticks = ticks(runs["board"])
    assert len(board_ticks) == 151 and "board" not in board_ticks[0]
    phases = _phases(runs["board"])
    for t in board_ticks[1:]:
        entry = t["board"]["state"]
        assert np.array_equal(np.frombuffer(entry["seq"], "<i8"), np.full(5, t["k"] - 1))
        assert np.array_equal(np.frombuffer(entry["values"]["phase"], "<f8"), phases[t["k"] - 1])
