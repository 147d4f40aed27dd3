"""Every mode writes the same run.mcap and summary.json; lockstep equals the engine; real time stays close."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import SCENARIOS, gridswarm, summary

from gridswarm.circular import order_parameter
from gridswarm.coordinator.record.reader import iter_messages, trajectories

pytestmark = pytest.mark.timeout(180)

AGENT_FIELDS = {"id", "pid", "host", "published", "received", "dropped", "overruns"}
RUN_FIELDS = {"run_id", "mode", "agents", "duration_s"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The shipped Kuramoto scenario (8 agents, 400 steps, K raised at t = 2 s) in all three modes."""
    base = tmp_path_factory.mktemp("runs")
    scenario = str(SCENARIOS / "kuramoto.toml")
    outs = {}
    for mode in ("engine", "lockstep", "realtime"):
        outs[mode] = base / mode
        # real time at half speed: 20 ms of wall time per step keeps 8 agents on 2 cores from overrunning
        gridswarm("run", scenario, "--mode", mode, "--set", "run.speed=0.5", "--out", str(outs[mode]))
    return outs


def _phases(out: Path) -> np.ndarray:
    tr = trajectories(out / "run.mcap", "kuramoto.state", "phase")
    ids = sorted(tr, key=lambda a: int(a.split("/")[1]))
    for a in ids:
        assert np.array_equal(tr[a].seq, np.arange(len(tr[a].seq))), f"{a}: steps missing or out of order"
    return np.stack([tr[a].value for a in ids], axis=1)  # (steps+1, N)


@pytest.mark.parametrize("mode", ["engine", "lockstep", "realtime"])
def test_every_mode_writes_the_same_form(runs: dict[str, Path], mode: str) -> None:
    s = summary(runs[mode])
    assert set(s) >= RUN_FIELDS and s["mode"] == mode and s["state"] == "done"
    assert len(s["agents"]) == 8
    for a in s["agents"]:
        assert set(a) >= AGENT_FIELDS
        assert a["published"] >= 401 and a["received"] > 0
    topics = {m.topic for m in iter_messages(runs[mode] / "run.mcap")}
    assert {f"gs/{s['run_id']}/kuramoto/{i}/state" for i in range(1, 9)} <= topics
    assert _phases(runs[mode]).shape == (401, 8)
    assert s["recorder"]["missing"] == {}


def test_distributed_runs_use_one_process_per_agent(runs: dict[str, Path]) -> None:
    for mode in ("lockstep", "realtime"):
        pids = {a["pid"] for a in summary(runs[mode])["agents"]}
        assert len(pids) == 8


def test_lockstep_equals_engine_exactly(runs: dict[str, Path]) -> None:
    engine, lockstep = _phases(runs["engine"]), _phases(runs["lockstep"])
    assert np.max(np.abs(engine - lockstep)) <= 1e-12
    # and the run is not trivial: K rises at t = 2 s and the oscillators lock
    assert order_parameter(engine[150]) < 0.9
    assert order_parameter(engine[-1]) > 0.99


def test_realtime_stays_within_tolerance_of_engine(runs: dict[str, Path]) -> None:
    """Tolerance 0.15 rad on any phase at any step. In real time an agent may use a neighbour value one step
    stale (or fresh) instead of exactly the previous step's, and the K step may land one step off. A one-step
    input error moves φ̇ by at most K·dt·max|φ̇_j| ≈ 4 · 0.01 · 3 = 0.12 rad/s, i.e. about 1.2e-3 rad per step;
    the synchronizing coupling contracts such errors, so they do not pile up over the 400 steps. A wrong model,
    a lost step or a mis-ordered input would show as errors of order 1 rad."""
    engine, realtime = _phases(runs["engine"]), _phases(runs["realtime"])
    wrapped = np.angle(np.exp(1j * (engine - realtime)))
    assert np.max(np.abs(wrapped)) < 0.15
    assert abs(order_parameter(engine[-1]) - order_parameter(realtime[-1])) < 0.01


def test_demo_on_its_embedded_default(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    proc = gridswarm("demo", "--out", str(out))
    s = summary(out)
    pids = {a["pid"] for a in s["agents"]}
    assert len(pids) >= 4 and all(a["host"] for a in s["agents"])
    sources = {m.envelope.src for m in iter_messages(out / "run.mcap") if m.envelope}
    assert {a["id"] for a in s["agents"]} <= sources
    assert s["family"] == "tcl" and "tcl/1" in proc.stdout and "recorded" in proc.stdout


@pytest.mark.parametrize("batch", [False, True])
def test_shard_hosts_equal_the_engine(runs: dict[str, Path], tmp_path: Path, batch: bool) -> None:
    """Three processes carrying 3 + 3 + 2 agents, each with its own id and keys — sending a message per agent, or
    one batch per shard — still give the engine's bits."""
    out = tmp_path / "shards"
    gridswarm("run", str(SCENARIOS / "kuramoto.toml"), "--mode", "lockstep",
              "--set", "launch.agents_per_process=3", "--set", f"launch.batch={str(batch).lower()}", "--out", str(out))
    s = summary(out)
    assert len({a["pid"] for a in s["agents"]}) == 3
    assert all(a["published"] >= 401 for a in s["agents"])
    assert np.max(np.abs(_phases(out) - _phases(runs["engine"]))) <= 1e-12
    batches = sum(1 for m in iter_messages(out / "run.mcap") if m.envelope and m.envelope.type.endswith(".batch"))
    assert batches == (3 * 401 if batch else 0)


def test_a_run_without_recording_ends_with_its_summary(tmp_path: Path) -> None:
    """``record.enabled = false`` (as the benchmarks run): the summary is the result, and nothing claims a
    recording that is not there."""
    out = tmp_path / "run"
    proc = gridswarm("run", str(SCENARIOS / "kuramoto.toml"), "--set", "kuramoto.n=3", "--set", "run.duration=0.3",
                     "--set", "record.enabled=false", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert summary(out)["state"] == "done" and not (out / "run.mcap").exists()
    said = " ".join(proc.stdout.split())
    assert "not recorded (record.enabled = false)" in said and "run.mcap" not in said, proc.stdout
