"""The state board in real runs: board and mesh both equal the engine, and only board ticks carry the step."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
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


def test_link_reports_too_long_for_the_wire_are_counted_not_sent(tmp_path: Path, kuramoto: Path) -> None:
    """All-to-all N = 1 500: a report of 1 499 senders is longer than one 64 KiB message, which every receiver
    would drop. The agents say so and count it; the run ends normally and the recording has the rest."""
    out = tmp_path / "run"
    sets = ["kuramoto.n=1500", "launch.agents_per_process=750", "launch.batch=true", "run.duration=0.03"]
    proc = gridswarm("run", str(kuramoto), *[x for s in sets for x in ("--set", s)], "--out", str(out))
    assert "link reports of 1500 agents were not sent" in " ".join(proc.stdout.split())
    result = summary(out)
    assert result["state"] == "done" and {a["links_unsent"] for a in result["agents"]} == {1}
    with (out / "run.mcap").open("rb") as f:
        topics = [channel.topic for _, channel, _ in make_reader(f).iter_messages()]
    assert not [t for t in topics if t.endswith("/links")]
    assert len([t for t in topics if t.endswith("/state")]) == 2 * 4  # 2 shard hosts' batches, steps 0…3
    assert len([t for t in topics if t.endswith("/status") and "/kuramoto/" in t]) == 1500
    assert any("link reports of 750 agents not sent" in p.read_text() for p in (out / "logs").iterdir())
