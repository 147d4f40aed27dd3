"""One agent of the bare-Zenoh lockstep floor (started by `lockstep.py`, one OS process each).

The same workload as a gridswarm Kuramoto agent with no framework around it: on tick k, wait for every other
agent's phase of step k−1, take one RK4 step (the model's own pure function), publish the new phase as a
msgpack map. ``--exchange mesh``: the phases come from the other agents (N(N−1) messages a step); ``hub``: tick
k carries all N phases of step k−1 (2N messages a step), the design of gridswarm's state board. Join handshake
as in gridswarm (subscribers, then an *alive* token; once every alive token is seen, a *ready* token) so no put
is lost to an undiscovered peer. Prints its final phase as one JSON line.
"""

from __future__ import annotations

import json
import queue
import threading

import msgpack
import numpy as np
import zenoh
from _common import Roll, agent_parser, bare_config

from gridswarm.agents.kuramoto import TWO_PI, rk4_step


class Inbox:
    """Other agents' phases by step; wakes the loop only when a step is complete (n − 1 values)."""

    def __init__(self, n: int, me: int) -> None:
        self.n, self.me = n, me
        self._phases: dict[int, np.ndarray] = {}
        self._count: dict[int, int] = {}
        self._cond = threading.Condition()

    def on_sample(self, sample: zenoh.Sample) -> None:
        msg = msgpack.unpackb(sample.payload.to_bytes())
        i, k = msg["i"], msg["k"]
        if i == self.me:
            return
        with self._cond:
            self._phases.setdefault(k, np.zeros((1, self.n)))[0, i] = msg["phase"]
            self._count[k] = self._count.get(k, 0) + 1
            if self._count[k] == self.n - 1:
                self._cond.notify_all()

    def take(self, k: int, timeout_s: float) -> np.ndarray:
        with self._cond:
            if not self._cond.wait_for(lambda: self._count.get(k, 0) == self.n - 1, timeout_s):
                raise TimeoutError(f"agent {self.me}: step {k} incomplete after {timeout_s:g} s")
            del self._count[k]
            return self._phases.pop(k)


def main(hub: str, run: str, me: int, n: int, steps: int, dt: float, omega: float, phase0: float,
         timeout_s: float, exchange: str = "mesh") -> float:
    inbox = Inbox(n, me)
    ticks: queue.SimpleQueue[tuple[int, float, np.ndarray | None]] = queue.SimpleQueue()
    ended = threading.Event()

    def on_tick(sample: zenoh.Sample) -> None:
        msg = msgpack.unpackb(sample.payload.to_bytes())
        phases = np.frombuffer(msg["phases"], dtype="<f8")[None, :] if "phases" in msg else None
        ticks.put((msg["k"], msg["K"], phases))

    weight = np.ones((1, n))
    weight[0, me] = 0.0  # all-to-all without self, as gridswarm's adjacency
    x, w = np.array([phase0]), np.array([omega])
    with zenoh.open(bare_config(hub, listening=False)) as session:
        subs = [
            session.declare_subscriber(f"bench/{run}/tick", on_tick),
            session.declare_subscriber(f"bench/{run}/end", lambda _s: ended.set()),
        ]
        if exchange == "mesh":
            subs.append(session.declare_subscriber(f"bench/{run}/state/*", inbox.on_sample))
        pub = session.declare_publisher(f"bench/{run}/state/{me}")
        alive = Roll(session, f"bench/{run}/alive")
        tokens = [session.liveliness().declare_token(f"bench/{run}/alive/{me}")]
        alive.wait({str(i) for i in range(n)} | {"coord"}, timeout_s)
        tokens.append(session.liveliness().declare_token(f"bench/{run}/ready/{me}"))
        for expected in range(steps + 1):
            k, coupling, phases = ticks.get(timeout=timeout_s)
            assert k == expected, f"tick {k} while expecting {expected}"
            if k > 0:
                u = phases if exchange == "hub" else inbox.take(k - 1, timeout_s)
                x = rk4_step(x, u, weight, w, coupling / n, dt)
            pub.put(msgpack.packb({"i": me, "k": k, "phase": float(x[0]), "omega": omega}))
        ended.wait(timeout_s)  # stay until the coordinator has every final state
        alive.close()
        for entity in [*tokens, pub, *subs]:
            entity.undeclare()
    return float(x[0])


if __name__ == "__main__":
    ap = agent_parser("one bare-Zenoh lockstep agent (internal to lockstep.py)")
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--exchange", choices=["mesh", "hub"], default="mesh")
    a = ap.parse_args()
    assert 0.0 <= a.phase0 < TWO_PI
    final = main(a.hub, a.run, a.index, a.n, a.steps, a.dt, a.omega, a.phase0, a.timeout, a.exchange)
    print(json.dumps({"index": a.index, "phase": final}), flush=True)
