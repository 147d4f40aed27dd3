"""A hardware bridge, batching shard hosts and agents_per_process > 1 in one launched run: the coordinator, the
recorder and every agent read one process plan, so they agree on who may send batches.

`gridswarm run` on the ch. 3 networked-TCL scenario (family tcl_net: each TCL hears its ring neighbours), 12
agents: tcl_net/3–6 are the board's four LEDs (the real firmware in simavr, behind ``gridswarm bridge arduino``),
the other eight run in shard hosts of three that batch. The bridge sits in the middle of the population, so a
shard grouping that ignored it (the drift this plan replaced) would put different agents in the coordinator's
shards than in the launcher's. The recording is read with the official mcap reader and msgpack only.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import msgpack
import pytest
from mcap.reader import make_reader
from support import SCENARIOS, gridswarm, processes_mentioning, summary

from gridswarm.hardware.build import build

pytestmark = pytest.mark.timeout(180)

IDS = [f"tcl_net/{i}" for i in range(1, 13)]
LEDS = IDS[2:6]
SHARDS = [IDS[0:2] + IDS[6:7], IDS[7:10], IDS[10:12]]  # the rest, in population order, three to a process
STEPS = 60  # 3 h of 180 s steps: 3 wall s at speed 3600 (one board second per simulated hour)


def recorded(mcap: Path) -> tuple[dict[str, list[int]], dict[str, tuple[str, list[str]]], dict[str, dict]]:
    """Per agent the seqs of its states, per key the (type, ids) of its batches, per agent its last link report."""
    seqs: defaultdict[str, list[int]] = defaultdict(list)
    batches: dict[str, tuple[str, list[str]]] = {}
    links: dict[str, dict] = {}
    with mcap.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            env = msgpack.unpackb(message.data)
            sender = "/".join(channel.topic.split("/")[2:4])
            if channel.topic.endswith("/state"):
                carried = env["body"]["ids"] if env["type"].endswith(".batch") else [env["src"]]
                if env["type"].endswith(".batch"):
                    batches[sender] = (env["type"], carried)
                for a in carried:
                    seqs[a].append(env["seq"])
            elif channel.topic.endswith("/links"):
                links[sender] = env["body"]
    return seqs, batches, links


def test_bridged_and_batched_shard_agents_in_one_run(tmp_path: Path) -> None:
    build()  # before the run's clock starts
    out = tmp_path / "run"
    bridge = f'[{{ids = {json.dumps(LEDS)}, command = ["bridge", "arduino", "--simavr"]}}]'
    gridswarm("run", str(SCENARIOS / "ch3_net.toml"), "--out", str(out), "--mode", "realtime",
              "--set", "tcl_net.n=12", "--set", "tcl_net.degree=2", "--set", "run.dt=180", "--set", "run.speed=3600",
              "--set", f"run.duration={STEPS * 180}", "--set", "timing.join_timeout_s=60",
              "--set", "launch.agents_per_process=3", "--set", "launch.batch=true", "--set", f"launch.bridges={bridge}",
              timeout=150)
    assert processes_mentioning(str(out)) == []
    s = summary(out)
    assert s["state"] == "done" and [a["id"] for a in s["agents"]] == IDS, s
    assert {a["state"] for a in s["agents"]} == {"done"}
    assert s["recorder"]["missing"] == {} and s["recorder"]["rejected"] == {}
    assert "src_mismatch" not in s["coordinator"]["dropped"], s["coordinator"]
    for a in s["agents"]:
        assert "src_mismatch" not in a["dropped"], a
    assert len({a["pid"] for a in s["agents"]}) == 4  # the bridge and three shard hosts

    seqs, batches, links = recorded(out / "run.mcap")
    assert batches == {shard[0]: ("tcl.state.batch", shard) for shard in SHARDS}  # batches: exactly the shards'
    published = {a["id"]: a["published"] for a in s["agents"]}
    for a in IDS:
        assert seqs[a] == sorted(set(seqs[a])), a  # every state once
        if a in LEDS:  # a state per step with a fresh board report (the bridge has no links to report)
            assert len(seqs[a]) == published[a] > STEPS // 2, (a, published[a])
        else:
            assert seqs[a] == list(range(STEPS + 1)), a
    # each software TCL heard both its ring neighbours — through a shard's batch, and from the bridge's LEDs
    for shard in SHARDS:
        for a in shard:
            heard = dict(zip(links[a]["src"], links[a]["received"], strict=True))
            i = IDS.index(a)
            assert set(heard) == {IDS[i - 1], IDS[(i + 1) % 12]}, (a, heard)
            assert min(heard.values()) > STEPS // 2, (a, heard)
