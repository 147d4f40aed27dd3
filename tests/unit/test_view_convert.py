"""The message → Rerun conversion shared by the live viewer and replay (pure numpy, no Rerun, no network)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gridswarm.circular import order_parameter
from gridswarm.coordinator.view.convert import Converter, swarm_path
from gridswarm.coordinator.view.snapshot import Snapshot

pytestmark = pytest.mark.timeout(30)

RUN = "r1"


def state(agent: str, k: int, **body: float) -> dict:
    return {"type": "kuramoto.state", "src": agent, "seq": k, "t_sim": 0.1 * k, "body": body}


def test_every_numeric_field_becomes_a_series_with_both_timelines() -> None:
    conv = Converter()
    msgs = [state("kuramoto/1", k, phase=0.1 * k, omega=1.0) for k in range(5)]
    conv.add(f"gs/{RUN}/kuramoto/1/state", msgs, [1000 + k for k in range(5)])
    batch = conv.take(final=True)
    cols = next(c for c in batch.scalars if "/kuramoto/1/state/phase" in c.values)
    assert np.allclose(cols.t_sim, 0.1 * np.arange(5)) and list(cols.wall_ns) == [1000, 1001, 1002, 1003, 1004]
    assert np.allclose(cols.values["/kuramoto/1/state/phase"], 0.1 * np.arange(5))
    assert set(cols.values) == {"/kuramoto/1/state/phase", "/kuramoto/1/state/omega"}
    assert batch.n_scalars() >= 10


def test_an_optional_field_that_comes_and_goes_stays_aligned_with_the_times() -> None:
    conv = Converter()
    topic = f"gs/{RUN}/tcl/1/state"
    conv.add(topic, [{"type": "tcl.state", "t_sim": 0.0, "body": {"T": 20.0}}], [1])
    conv.add(topic, [{"type": "tcl.state", "t_sim": 1.0, "body": {"T": 21.0, "f": 0.5}}], [2])
    conv.add(topic, [{"type": "tcl.state", "t_sim": 2.0, "body": {"T": 22.0}}], [3])
    cols = next(c for c in conv.take().scalars if "/tcl/1/state/T" in c.values)
    assert list(cols.values["/tcl/1/state/T"]) == [20.0, 21.0, 22.0]
    f = cols.values["/tcl/1/state/f"]
    assert math.isnan(f[0]) and f[1] == 0.5 and math.isnan(f[2])


def test_a_shard_batch_body_fans_out_to_one_series_per_agent() -> None:
    conv = Converter()
    body = {"ids": ["tcl/1", "tcl/2"], "T": [20.0, 21.0], "s": [0, 1]}
    conv.add(f"gs/{RUN}/tcl/1/state", [{"type": "tcl.state", "t_sim": 0.0, "body": body}], [5])
    batch = conv.take(final=True)
    values = {p: v for c in batch.scalars for p, v in c.values.items()}
    assert values["/tcl/2/state/T"][0] == 21.0 and values["/tcl/1/state/s"][0] == 0
    assert values[swarm_path("tcl", "s", "sum")][0] == 1  # Σ s over the population


def test_phase_frames_wait_for_complete_steps_and_carry_the_order_parameter() -> None:
    conv = Converter()
    rng = np.random.default_rng(1)
    phases = rng.uniform(0, 2 * math.pi, (3, 4))  # 3 steps × 4 agents
    for j in range(4):
        conv.add(f"gs/{RUN}/kuramoto/{j + 1}/state", [state(f"kuramoto/{j + 1}", 0, phase=phases[0, j])], [1])
    conv.add(f"gs/{RUN}/kuramoto/1/state", [state("kuramoto/1", 1, phase=phases[1, 0])], [2])  # step 1: 1 of 4
    first = conv.take()
    assert len(first.frames) == 1 and np.allclose(first.frames[0].t_sim, [0.0])  # step 1 is not complete yet
    for j in range(1, 4):
        conv.add(f"gs/{RUN}/kuramoto/{j + 1}/state", [state(f"kuramoto/{j + 1}", 1, phase=phases[1, j])], [3])
    second = conv.take()
    frames = second.frames[0]
    assert np.allclose(frames.t_sim, [0.1]) and np.allclose(frames.positions[0, :, 0], np.cos(phases[1]))
    r = next(c for c in second.scalars if swarm_path("kuramoto", "phase", "order_parameter") in c.values)
    assert r.values[swarm_path("kuramoto", "phase", "order_parameter")][0] == pytest.approx(order_parameter(phases[1]))


def test_snapshot_holds_the_last_value_of_an_agent_that_skipped_a_step() -> None:
    snap = Snapshot()
    snap.push("a/1", [0.0, 1.0, 2.0], [1, 2, 3], [10.0, 11.0, 12.0])
    snap.push("a/2", [0.0, 2.0], [1, 3], [20.0, 22.0])
    times, _, grid = snap.frames(10_000, final=True)
    assert list(times) == [0.0, 1.0, 2.0]
    assert grid.tolist() == [[10.0, 20.0], [11.0, 20.0], [12.0, 22.0]]


def test_links_status_and_coordinator_messages_feed_the_network_panel() -> None:
    conv = Converter()
    links = {"src": ["kuramoto/2"], "received": [90], "lost": [10], "duplicated": [0], "reordered": [0],
             "delay_p50_ms": [1.0], "delay_p99_ms": [5.0], "delay_max_ms": [9.0]}
    conv.add(f"gs/{RUN}/kuramoto/1/links", [{"type": "agent.links", "t_sim": 2.0, "body": links}], [7])
    status = {"state": "done", "dropped": {"duplicate": 3}}
    conv.add(f"gs/{RUN}/kuramoto/1/status", [{"type": "agent.status", "t_sim": 2.0, "body": status}], [8])
    conv.add(f"gs/{RUN}/coord/tick", [{"type": "coord.tick", "seq": 0, "t_sim": 0.0, "body": {"k": 0,
                                                                                            "refs": {"K": 1.5}}}], [9])
    batch = conv.take()
    values = {p: v for c in batch.scalars for p, v in c.values.items()}
    assert values["/kuramoto/1/links/loss"][0] == pytest.approx(0.1)
    assert values["/network/drops/duplicate"][0] == 3 and values["/coord/refs/K"][0] == 1.5
    assert batch.graph is not None and ("kuramoto/2", "kuramoto/1") in batch.graph.links
    panel = next(n for n in batch.notes if n.markdown).text
    assert "kuramoto/2 → kuramoto/1" in panel and "duplicate: 3" in panel
