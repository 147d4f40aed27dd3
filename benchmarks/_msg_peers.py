"""The processes of `messaging.py`: one publisher and the two receivers (started by it, one OS process each).

``publish``: pre-encodes M gridswarm envelopes (so encoding is not what paces it), waits for the receiver's
ready token, puts them as fast as it can — reliable, congestion control BLOCK, so a slow receiver
throttles it instead of losing messages — reports, and stays up until its stdin closes so nothing in flight is
cut off by closing the session.

``receive --path bare|gridswarm``: listens (the hub), counts samples in a callback and reports the receive
rate between the first and the last one. Both paths take ``payload.to_bytes()`` and a clock reading per
sample; ``gridswarm`` instead calls the callback an agent's state subscriber has (`gridswarm.runtime.agent`):
``NeighbourTable.on_zenoh(sample)`` — key and payload off the sample, decode, validation, link statistics,
table update.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections.abc import Callable

import zenoh
from _common import Roll, bare_config

from gridswarm.agents.kuramoto import STATE, TWO_PI
from gridswarm.runtime.neighbours import NeighbourTable
from gridswarm.wire import encode

SOURCE = "kuramoto/1"
KEY = f"gs/bench/{SOURCE}/state"  # the shape gridswarm's agents publish on
IDLE_S = 3.0  # the receiver gives up this long after the last sample
TIMEOUT_S = 120.0


def publish(hub: str, count: int) -> None:
    dt = 0.01
    payloads = [encode(STATE.name, SOURCE, k, k * dt, {"phase": (0.1 * k) % TWO_PI, "omega": 1.0})
                for k in range(count)]
    with zenoh.open(bare_config(hub, listening=False)) as session:
        pub = session.declare_publisher(KEY, congestion_control=zenoh.CongestionControl.BLOCK,
                                        reliability=zenoh.Reliability.RELIABLE)
        # Not `pub.matching_status`: in peer mode it reads True before the link to the hub exists, and the
        # first puts vanish. The receiver's token, declared after its subscriber, arrives behind it on the link.
        receiver = Roll(session, "gs/bench/ready")
        receiver.wait({"rx"}, TIMEOUT_S)
        t0, cpu0 = time.perf_counter(), time.thread_time()
        for payload in payloads:
            pub.put(payload)
        send_s, cpu_s = time.perf_counter() - t0, time.thread_time() - cpu0
        # busy ≈ 1: put() never waited on the receiver, so the publisher (not the receiver) set the pace.
        print(json.dumps({"sent": count, "send_s": send_s, "busy": cpu_s / send_s, "bytes": len(payloads[-1])}),
              flush=True)
        sys.stdin.read()  # until the benchmark has the receiver's report
        receiver.close()
        pub.undeclare()


class Counter:
    """Counts samples and keeps the first and last receive time (perf_counter, s)."""

    def __init__(self, expected: int) -> None:
        self.expected = expected
        self.n = 0
        self.first = self.last = 0.0
        self.done = threading.Event()

    def tick(self) -> None:
        self.last = time.perf_counter()
        if self.n == 0:
            self.first = self.last
        self.n += 1
        if self.n == self.expected:
            self.done.set()


def receive(hub: str, count: int, path: str) -> dict[str, object]:
    c = Counter(count)
    # Agent kuramoto/2's table of its neighbour kuramoto/1 on the "state" channel, coupled through "phase".
    table = NeighbourTable(["kuramoto/1", "kuramoto/2"], [0], ("phase",), STATE.name, "state")

    def bare(sample: zenoh.Sample) -> None:
        sample.payload.to_bytes()
        c.tick()

    def gridswarm(sample: zenoh.Sample) -> None:
        table.on_zenoh(sample)
        c.tick()

    callback: Callable[[zenoh.Sample], None] = {"bare": bare, "gridswarm": gridswarm}[path]
    with zenoh.open(bare_config(hub, listening=True)) as session:
        sub = session.declare_subscriber("gs/bench/*/*/state", callback)
        token = session.liveliness().declare_token("gs/bench/ready/rx")
        print(json.dumps({"ready": True}), flush=True)
        seen, deadline = -1, time.monotonic() + TIMEOUT_S
        while not c.done.wait(IDLE_S):  # stop at M, or once samples stop coming
            if (c.n == seen and c.n > 0) or time.monotonic() > deadline:
                break
            seen = c.n
        token.undeclare()
        sub.undeclare()
    span = c.last - c.first
    report: dict[str, object] = {"path": path, "received": c.n, "lost": count - c.n, "span_s": span,
                                 "msg_per_s": (c.n - 1) / span if c.n > 1 and span > 0 else 0.0}
    if path == "gridswarm":
        report.update(table_received=table.received, dropped=table.drops.by_reason(),
                      link_lost=sum(table.link_report()["lost"]))
    return report


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="publisher / receivers of messaging.py (internal)")
    ap.add_argument("role", choices=["publish", "receive"])
    ap.add_argument("--hub", required=True)
    ap.add_argument("--count", type=int, required=True)
    ap.add_argument("--path", choices=["bare", "gridswarm"], default="bare")
    a = ap.parse_args()
    if a.role == "publish":
        publish(a.hub, a.count)
    else:
        print(json.dumps(receive(a.hub, a.count, a.path)), flush=True)
