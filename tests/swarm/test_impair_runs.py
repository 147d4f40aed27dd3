"""Emulated impairments in agent runs: lockstep equals the engine under each, and the links measure them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import gridswarm

from gridswarm.coordinator.record.reader import iter_messages, trajectories

pytestmark = pytest.mark.timeout(120)

BASE = """
[run]
name = "imp"
family = "kuramoto"
seed = 3
dt = 0.01
duration = {duration}
mode = "lockstep"
[kuramoto]
n = {n}
coupling = 3.0
omega_std = 0.5
graph = "{graph}"
[net]
mode = "emulated"
"""
MIXED = """
[[net.links]]
src = "kuramoto/1"
delay_s = 0.05
jitter = "uniform"
jitter_s = 0.1
loss = 0.2
[[net.links]]
dst = "kuramoto/3"
burst = { p_enter = 0.1, p_leave = 0.3 }
down = [[1.0, 2.0]]
corrupt = { field = "phase", bias = 0.5, noise = 0.1, start = 0.5, end = 1.5 }
"""


def _scenario(tmp_path: Path, rules: str, n: int = 5, duration: float = 3.0, graph: str = "ring") -> Path:
    path = tmp_path / "imp.toml"
    path.write_text(BASE.format(n=n, duration=duration, graph=graph) + rules)
    return path


def _last_links(mcap: Path) -> dict[str, dict]:
    last = {}
    for m in iter_messages(mcap):
        if m.envelope and m.envelope.type == "agent.links":
            last[m.envelope.src] = m.envelope.body
    return last


def _link(links: dict[str, dict], dst: str, src: str) -> dict[str, float]:
    body = links[dst]
    i = body["src"].index(src)
    return {k: body[k][i] for k in body if k not in ("src", "channel")}


def test_lockstep_equals_engine_under_every_impairment(tmp_path: Path) -> None:
    """Delay with jitter, Bernoulli and bursty loss, a down window and corruption, with shard hosts."""
    scenario = str(_scenario(tmp_path, MIXED))
    gridswarm("run", scenario, "--mode", "engine", "--out", str(tmp_path / "engine"))
    gridswarm("run", scenario, "--mode", "lockstep", "--set", "launch.agents_per_process=2",
              "--out", str(tmp_path / "lockstep"))
    gridswarm("run", scenario, "--mode", "engine", "--set", "net.mode=none", "--out", str(tmp_path / "clean"))
    engine, lockstep, clean = (trajectories(tmp_path / d / "run.mcap", "kuramoto.state", "phase")
                               for d in ("engine", "lockstep", "clean"))
    assert max(np.max(np.abs(engine[a].value - lockstep[a].value)) for a in engine) <= 1e-12
    assert max(np.max(np.abs(engine[a].value - clean[a].value)) for a in engine) > 0.1  # it did something
    links = _last_links(tmp_path / "lockstep" / "run.mcap")
    down = _link(links, "kuramoto/3", "kuramoto/4")
    assert down["lost"] >= 100  # the 1–2 s window alone is 100 steps
    delayed = _link(links, "kuramoto/2", "kuramoto/1")
    assert 50 <= delayed["delay_p50_ms"] <= 160 and delayed["delay_max_ms"] >= 100


def test_ten_percent_emulated_loss_is_measured_as_ten_percent(tmp_path: Path) -> None:
    scenario = _scenario(tmp_path, '[[net.links]]\nloss = 0.1\n', n=3, duration=6.0, graph="all")
    gridswarm("run", str(scenario), "--out", str(tmp_path / "run"))
    for dst, body in _last_links(tmp_path / "run" / "run.mcap").items():
        for src, lost, received in zip(body["src"], body["lost"], body["received"], strict=True):
            rate = lost / (lost + received)
            assert 0.07 <= rate <= 0.13, (dst, src, rate)


def test_realtime_constant_delay_is_measured_at_the_receiver(tmp_path: Path) -> None:
    """250 ms emulated on one source's links, in real time: receive − publish is 250 ± 20 ms."""
    rules = '[[net.links]]\nsrc = "kuramoto/1"\ndelay_s = 0.25\n'
    scenario = _scenario(tmp_path, rules, n=3, duration=2.0, graph="all")
    gridswarm("run", str(scenario), "--mode", "realtime", "--out", str(tmp_path / "rt"))
    links = _last_links(tmp_path / "rt" / "run.mcap")
    for dst in ("kuramoto/2", "kuramoto/3"):
        delayed = _link(links, dst, "kuramoto/1")
        assert 230 <= delayed["delay_p50_ms"] <= 270, delayed
        assert _link(links, dst, "kuramoto/2" if dst == "kuramoto/3" else "kuramoto/3")["delay_p50_ms"] < 50
