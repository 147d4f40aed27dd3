"""Generators as agents over Zenoh: a tie-line trip from the coordinator's timeline, in a distributed lockstep run
(one process per generator), makes the two areas lose their mutual lock; and that run equals the engine exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import SCENARIOS, gridswarm, summary

from gridswarm.coordinator.record.reader import trajectories

pytestmark = pytest.mark.timeout(240)
TRIP_S = 5.0  # scenarios/ch4_tie_trip.toml


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("ch4")
    out = {}
    for mode in ("engine", "lockstep"):
        out[mode] = base / mode
        gridswarm("run", str(SCENARIOS / "ch4_tie_trip.toml"), "--mode", mode, "--out", str(out[mode]))
    return out


def _angles(out: Path) -> tuple[np.ndarray, np.ndarray]:
    tr = trajectories(out / "run.mcap", "generator.phys", "delta")
    ids = sorted(tr, key=lambda a: int(a.split("/")[1]))
    assert ids == [f"generator/{i}" for i in range(1, 5)]
    for a in ids:
        assert np.array_equal(tr[a].seq, np.arange(len(tr[a].seq))), f"{a}: steps missing or out of order"
    return tr[ids[0]].t_sim, np.stack([tr[a].value for a in ids], axis=1)


def test_lockstep_run_uses_one_process_per_generator(runs: dict[str, Path]) -> None:
    s = summary(runs["lockstep"])
    assert s["state"] == "done" and len({a["pid"] for a in s["agents"]}) == 4
    assert s["recorder"]["missing"] == {}


def test_lockstep_equals_engine_exactly(runs: dict[str, Path]) -> None:
    _, engine = _angles(runs["engine"])
    _, lockstep = _angles(runs["lockstep"])
    assert engine.shape == lockstep.shape == (501, 4)
    assert np.array_equal(engine, lockstep)


def test_tie_trip_breaks_the_inter_area_lock(runs: dict[str, Path]) -> None:
    t, delta = _angles(runs["lockstep"])
    d = np.unwrap(delta, axis=0)
    inter, intra1, intra2 = d[:, 2] - d[:, 0], d[:, 1] - d[:, 0], d[:, 3] - d[:, 2]
    before, after = t <= TRIP_S, t >= TRIP_S + 2.0
    assert np.ptp(inter[before]) < 1e-6  # locked (the run starts in its locked state)
    slip = np.polyfit(t[after], inter[after], 1)[0]
    assert abs(slip) > 2.0  # rad/s: area 2 now runs at its own frequency
    for intra in (intra1, intra2):  # each area keeps its own lock
        assert np.ptp(intra[after]) < 0.1
