"""An outsider on a run's bus: plain zenoh-python and msgpack, no gridswarm code. It reads where the run listens
from the run's own ``OUT/scenario.toml`` and forges messages until the file ``OUT/outsider.stop`` appears, then
prints what it sent as JSON.

    python outsider.py OUT coord     forgeries of every coordinator message, and agents' states, unsigned or with
                                     a made-up MAC
    python outsider.py OUT flood     60 KB payloads on invented keys and on a genuine agent's key
    python outsider.py OUT seqjump   one state of kuramoto/2 with seq 10**6, as soon as the run steps
"""

from __future__ import annotations

import json
import os
import sys
import time
import tomllib
from collections import Counter
from pathlib import Path

import msgpack
import zenoh

VICTIM = "kuramoto/2"


def envelope(type_: str, src: str, seq: int, t_sim: float, body: dict) -> bytes:
    """The wire format as documented (docs/architecture.md §2), written by hand."""
    return msgpack.packb({"v": 1, "type": type_, "src": src, "seq": seq, "t_sim": t_sim, "t_pub": time.time_ns(),
                          "body": body})


def coordinator_forgeries(run: str, i: int) -> list[tuple[str, bytes]]:
    """One of each coordinator message an outsider could use to end, steer or hijack the run."""
    coord = f"gs/{run}/coord"
    refs = {"K": 40.0}  # far from the scenario's coupling: a run that took it would be visibly different
    return [
        (f"{coord}/status", envelope("coord.status", "coordinator/0", i, 0.0, {"state": "end", "agents": []})),
        (f"{coord}/status", envelope("coord.status", "coordinator/0", i, 0.0, {"state": "abort", "reason": "forged"})),
        (f"{coord}/tick", envelope("coord.tick", "coordinator/0", 1 + i % 50, 0.01, {"k": 1 + i % 50, "refs": refs})),
        (f"{coord}/ref", envelope("coord.ref", "coordinator/0", i, 0.0, {"refs": refs})),
        (f"{coord}/event", envelope("coord.event", "coordinator/0", i, 0.0, {"name": "forged", "refs": refs})),
        (f"{coord}/run", envelope("coord.run", "coordinator/0", i, 0.0, {
            "run_id": run, "mode": "lockstep", "epoch_ns": time.time_ns(), "seed": 1, "dt": 0.01, "steps": 5,
            "speed": 1.0})),
        (f"{coord}/resume", envelope("coord.resume", "coordinator/0", i, 0.0, {
            "ids": [VICTIM], "k": 1, "since": 0, "x": [0.0, 0.0], "refs": refs, "cols": [], "fields": []})),
        (f"gs/{run}/{VICTIM}/state", envelope("kuramoto.state", VICTIM, 1 + i % 400, 0.01 * (1 + i % 400),
                                              {"phase": 3.0, "omega": 9.0})),
    ]


def flood(run: str, i: int) -> list[tuple[str, bytes]]:
    junk = os.urandom(60_000)
    return [(f"gs/{run}/kuramoto/{1000 + i}/state", junk), (f"gs/{run}/invented/{i}/x", junk),
            (f"gs/{run}/{VICTIM}/state", junk)]


def label(key_expr: str, kind: str) -> str:
    """What a forgery is counted as: coord/<channel>, states or flood."""
    parts = key_expr.split("/")
    return "/".join(parts[2:4]) if parts[2] == "coord" else "flood" if kind == "flood" else "states"


def main(out: Path, kind: str) -> None:
    scenario = tomllib.loads((out / "scenario.toml").read_text())
    run, endpoint = scenario["run"]["name"], scenario["bus"]["rendezvous"]
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("peer"))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/retry", json.dumps({"period_init_ms": 50, "period_max_ms": 250}))
    sent: Counter[str] = Counter()
    stop = out / "outsider.stop"
    with zenoh.open(conf) as session:
        print("connected", flush=True)
        i = 0
        while not stop.exists():
            if kind == "seqjump":
                if (out / "logs" / "coordinator.log").exists() and "ready after" in (
                        out / "logs" / "coordinator.log").read_text() and not sent:
                    time.sleep(0.5)  # into the run: the victim's window has moved
                    session.put(f"gs/{run}/{VICTIM}/state", envelope("kuramoto.state", VICTIM, 10**6, 1e4,
                                                                     {"phase": 3.0, "omega": 9.0}))
                    sent["seqjump"] += 1
                time.sleep(0.02)
                continue
            batch = coordinator_forgeries(run, i) if kind == "coord" else flood(run, i)
            for k, payload in batch:
                mac = os.urandom(32) if i % 2 else None  # unsigned, or a MAC the outsider cannot make right
                session.put(k, payload, attachment=mac)
                sent[label(k, kind)] += 1
            i += 1
            time.sleep(0.002)
    print(json.dumps({"sent": dict(sent), "total": sum(sent.values())}), flush=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2])
