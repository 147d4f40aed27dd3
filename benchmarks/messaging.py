"""Messages/s through gridswarm's agent message path against bare zenoh-python pub/sub, in one run.

A publisher process sends M gridswarm envelopes (``kuramoto.state`` bodies from `gridswarm.wire.encode`) to one
key as fast as it can, reliable with congestion control BLOCK, over loopback to a receiver process that listens:

* bare — a zenoh-python subscriber callback that takes ``payload.to_bytes()`` and counts;
* gridswarm — the same callback calling ``NeighbourTable.on_sample(key, payload)`` as an agent does (decode,
  envelope and body validation, link statistics, neighbour-table update).

Rate = (received − 1) / (last − first receive time), measured in the receiver, so start-up and a publisher that
runs ahead (it blocks when the receiver falls behind) do not count. Receivers run one at a time — two at once
would pace each other through the shared publisher and share the 2 cores — alternating order per round; the
best round is reported (the median too), and every round checks that all M arrived (loss is reported).
The publisher's busy fraction (CPU/wall of its sending thread) near 1 means it, not the receiver, set the pace.

For where the time goes, the same envelopes also go through the pieces in this process, without Zenoh:
``msgpack.unpackb`` alone, `gridswarm.wire.decode` (unpack + validation), ``NeighbourTable.on_sample``, and
``NeighbourTable.on_samples`` taking them as a real-time agent's drain does, a step's worth at a time.
"""

from __future__ import annotations

import statistics
import timeit
from typing import Any

import msgpack
from _common import busy, children, free_endpoint, machine, read_json_line, spawn, table
from _msg_peers import KEY, SOURCE

from gridswarm.agents.kuramoto import STATE, TWO_PI
from gridswarm.runtime.neighbours import NeighbourTable
from gridswarm.wire import decode, encode

GOAL = 0.60  # gridswarm / bare, at least
PATHS = ("bare", "gridswarm")
DRAIN = 31  # samples per `NeighbourTable.on_samples` call in process: one real-time step's at N = 32 all-to-all


def one_round(path: str, count: int) -> dict[str, Any]:
    hub = free_endpoint()
    with children() as procs:
        rx = spawn("_msg_peers.py", ["receive", "--hub", hub, "--count", str(count), "--path", path])
        procs.append(rx)
        read_json_line(rx.stdout, f"{path} receiver")  # it listens before the publisher connects
        tx = spawn("_msg_peers.py", ["publish", "--hub", hub, "--count", str(count)], stdin=True)
        procs.append(tx)
        sent = read_json_line(tx.stdout, "publisher")
        got = read_json_line(rx.stdout, f"{path} receiver")
        assert tx.stdin is not None
        tx.stdin.close()  # the publisher may now close its session
        rx.wait(30)
        tx.wait(30)
    if got["received"] < 2:
        raise RuntimeError(f"{path} receiver got {got['received']} of {count} messages")
    return {**got, "publisher_msg_per_s": sent["sent"] / sent["send_s"], "publisher_busy": sent["busy"],
            "payload_bytes": sent["bytes"]}


def in_process(count: int = 20_000) -> dict[str, float]:
    """µs per message of each piece of the agent path, best of 5 (the least disturbed by other load)."""
    payloads = [encode(STATE.name, SOURCE, k, k * 0.01, {"phase": (0.1 * k) % TWO_PI, "omega": 1.0})
                for k in range(count)]

    def table_path() -> None:
        table = NeighbourTable(["kuramoto/1", "kuramoto/2"], [0], ("phase",), STATE.name, "state")
        for p in payloads:
            table.on_sample(KEY, p)

    drains = [[(KEY, p, None, 0) for p in payloads[i : i + DRAIN]] for i in range(0, count, DRAIN)]

    def drained() -> None:  # as a real-time agent's `Intake.drain` hands them over, a step's at a time
        table = NeighbourTable(["kuramoto/1", "kuramoto/2"], [0], ("phase",), STATE.name, "state")
        for batch in drains:
            table.on_samples(batch)

    pieces = {"unpackb": lambda: [msgpack.unpackb(p) for p in payloads],
              "decode": lambda: [decode(p) for p in payloads], "on_sample": table_path, "on_samples": drained}
    return {name: round(1e6 * min(timeit.repeat(fn, number=1, repeat=5)) / count, 2) for name, fn in pieces.items()}


def benchmark(count: int, rounds: int, log) -> dict[str, Any]:
    env = {**machine(), "cpu_busy_before_pct": busy()}
    runs: dict[str, list[dict[str, Any]]] = {p: [] for p in PATHS}
    for r in range(rounds):
        for path in PATHS if r % 2 == 0 else PATHS[::-1]:  # alternate so drift in load hits both alike
            runs[path].append(one_round(path, count))
            log(f"round {r + 1}/{rounds} {path}: {runs[path][-1]['msg_per_s']:,.0f} msg/s, "
                f"lost {runs[path][-1]['lost']}")
    figures = {}
    for path, rs in runs.items():
        best = max(x["msg_per_s"] for x in rs)  # the least disturbed round: others share this machine
        figures[path] = {
            "msg_per_s": round(best),
            "median_msg_per_s": round(statistics.median(x["msg_per_s"] for x in rs)),
            "runs_msg_per_s": [round(x["msg_per_s"]) for x in rs],
            "us_per_msg": round(1e6 / best, 2),
            "lost": sum(x["lost"] for x in rs),
            "publisher_busy": round(statistics.median(x["publisher_busy"] for x in rs), 2),
        }
    gs = runs["gridswarm"]
    figures["gridswarm"]["dropped_by_validation"] = sum(sum(x["dropped"].values()) for x in gs)
    figures["gridswarm"]["table_received"] = sum(x["table_received"] for x in gs)
    ratio = figures["gridswarm"]["msg_per_s"] / figures["bare"]["msg_per_s"]
    pieces = in_process()
    return {
        "benchmark": "messaging", "unit": "msg/s", "goal": f"gridswarm/bare >= {GOAL}", "messages": count,
        "rounds": rounds, "statistic": "best round (median also given)", "payload_bytes": gs[0]["payload_bytes"],
        "machine": env,
        "bare": figures["bare"], "gridswarm": figures["gridswarm"],
        "ratio": round(ratio, 3), "meets_goal": ratio >= GOAL,
        "median_ratio": round(figures["gridswarm"]["median_msg_per_s"] / figures["bare"]["median_msg_per_s"], 3),
        "overhead_us_per_msg": round(figures["gridswarm"]["us_per_msg"] - figures["bare"]["us_per_msg"], 2),
        "in_process_us_per_msg": pieces,
    }


def print_report(rep: dict[str, Any]) -> None:
    rows = [(p, f"{rep[p]['msg_per_s']:,}", f"{rep[p]['us_per_msg']:.1f}", rep[p]["lost"], rep[p]["publisher_busy"])
            for p in PATHS]
    m = rep["machine"]
    print(f"{rep['messages']:,} messages of {rep['payload_bytes']} B per round, best of {rep['rounds']} round(s); "
          f"{m['cpus']} CPUs, {m['cpu_busy_before_pct']:.0f} % busy before")
    print(table(["receiver", "msg/s", "µs/msg", "lost", "publisher busy"], rows))
    print(f"gridswarm / bare = {rep['ratio']:.0%} (goal >= {GOAL:.0%}: {'yes' if rep['meets_goal'] else 'NO'}); "
          f"the agent path costs {rep['overhead_us_per_msg']:.1f} µs/msg more")
    p = rep["in_process_us_per_msg"]
    print(f"in process, no Zenoh: msgpack.unpackb {p['unpackb']:.2f} µs, wire.decode {p['decode']:.2f} µs, "
          f"NeighbourTable.on_sample {p['on_sample']:.2f} µs per message; drained {DRAIN} at a time "
          f"(on_samples) {p['on_samples']:.2f} µs, {p['on_sample'] / p['on_samples']:.2f}× faster")


if __name__ == "__main__":
    import argparse
    import json
    import sys

    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--messages", "-m", type=int, default=100_000, help="messages per round (default 100000)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds, each running both receivers (default 3)")
    ap.add_argument("--quick", action="store_true", help="5000 messages, 1 round (smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    a = ap.parse_args()
    quiet = a.json

    def log(text: str) -> None:
        if not quiet:
            print(text, file=sys.stderr, flush=True)

    report = benchmark(5000 if a.quick else a.messages, 1 if a.quick else a.rounds, log)
    if a.json:
        print(json.dumps(report))
    else:
        print_report(report)
