"""One agent of the bare-Zenoh real-time floor (started by `realtime.py`, one OS process each).

The workload of a gridswarm real-time Kuramoto agent with no framework around it: step k is due at
``epoch + k·dt`` on the wall clock; the agent sleeps until then, takes the newest phase it has from every other
agent, takes one RK4 step (the model's own pure function; unheard agents weigh 0, as gridswarm masks them) and
puts one msgpack tuple ``(i, k, phase)``; it reports its process's CPU seconds while it stepped, all threads, as a
gridswarm agent reports ``cpu_s``. Two ways to receive:

* ``drained`` — the subscriber feeds a Zenoh ring channel that the step drains once (``try_recv`` until
  empty), so Python wakes once per step, not per message; the ring keeps the newest samples, and the last one
  read from an agent wins;
* ``callback`` — a Python callback per message writes the phase into the array the step reads.

Paced by gridswarm's own `RealtimeClock` (steps 0…steps): a step is late when its work ends after the next step
is due, counted by `RealtimeClock.done`, as in a gridswarm agent. Start barrier: subscribers and publisher
first, then an *alive* token; once every alive token (and the benchmark's) is seen, a *ready* token; the benchmark
then declares the start token ``start/<epoch_ns>`` and undeclares it once it holds every report, which lets the
agents go. Prints one JSON line: its late steps out of the steps taken.
"""

from __future__ import annotations

import json
import threading
import time

import msgpack
import numpy as np
import zenoh
from _common import Roll, agent_parser, bare_config

from gridswarm.agents.kuramoto import TWO_PI, rk4_step
from gridswarm.runtime.clock import RealtimeClock


class Start:
    """The benchmark's start token: its key carries the epoch; its removal ends the run."""

    def __init__(self, session: zenoh.Session, prefix: str) -> None:
        self.epoch_ns: int | None = None
        self.started, self.ended = threading.Event(), threading.Event()
        self._sub = session.liveliness().declare_subscriber(f"{prefix}/*", self._on_token, history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.epoch_ns = int(str(sample.key_expr).rsplit("/", 1)[1])
            self.started.set()
        else:
            self.ended.set()

    def close(self) -> None:
        self._sub.undeclare()


class Neighbours:
    """Newest phase per agent, and whether it was heard at all (``heard`` multiplies the weights)."""

    def __init__(self, n: int) -> None:
        self.phase = np.zeros((1, n))
        self.heard = np.zeros((1, n))
        self.received = 0

    def on_sample(self, sample: zenoh.Sample) -> None:
        i, _k, phase = msgpack.unpackb(sample.payload.to_bytes())
        self.phase[0, i] = phase
        self.heard[0, i] = 1.0
        self.received += 1


def coupling_at(changes: list[tuple[int, float]], k: int) -> float:
    """K of step k from the change points ``[(k0, K0), (k1, K1), …]`` (k ascending, k0 = 0)."""
    return next(value for start, value in reversed(changes) if start <= k)


def main(hub: str, run: str, me: int, n: int, steps: int, dt: float, omega: float, phase0: float,
         changes: list[tuple[int, float]], variant: str, timeout_s: float) -> dict[str, int]:
    inbox = Neighbours(n)
    weight = np.ones((1, n))
    weight[0, me] = 0.0  # all-to-all without self, as gridswarm's adjacency
    x, w = np.array([phase0]), np.array([omega])
    with zenoh.open(bare_config(hub, listening=False)) as session:
        start = Start(session, f"bench/{run}/start")
        handler = zenoh.handlers.RingChannel(4 * n) if variant == "drained" else inbox.on_sample
        # REMOTE: every other agent's key, not this process's own puts
        sub = session.declare_subscriber(f"bench/{run}/state/*", handler, allowed_origin=zenoh.Locality.REMOTE)
        pub = session.declare_publisher(f"bench/{run}/state/{me}", reliability=zenoh.Reliability.RELIABLE,
                                        congestion_control=zenoh.CongestionControl.DROP, express=True)
        alive = Roll(session, f"bench/{run}/alive")
        tokens = [session.liveliness().declare_token(f"bench/{run}/alive/{me}")]
        alive.wait({str(i) for i in range(n)} | {"bench"}, timeout_s)
        tokens.append(session.liveliness().declare_token(f"bench/{run}/ready/{me}"))
        if not start.started.wait(timeout_s):
            raise TimeoutError(f"agent {me}: no start token after {timeout_s:g} s")
        assert start.epoch_ns is not None
        # gridswarm's own clock, so both sides sleep until due and count a late step the same way
        clock = RealtimeClock(steps, dt, 1.0, start.epoch_ns)
        cpu0, wall0 = time.process_time(), time.perf_counter()  # from here on, as a gridswarm agent counts its cpu_s
        for tick in clock:
            k = tick.k
            if variant == "drained":
                while (sample := sub.try_recv()) is not None:
                    inbox.on_sample(sample)
            if k > 0:
                x = rk4_step(x, inbox.phase.copy(), weight * inbox.heard, w, coupling_at(changes, k) / n, dt)
            pub.put(msgpack.packb((me, k, float(x[0]))))
            clock.done()
        report = {"index": me, "late": clock.overruns, "steps": steps + 1, "received": inbox.received,
                  "cpu_s": time.process_time() - cpu0, "wall_s": time.perf_counter() - wall0}
        print(json.dumps(report), flush=True)
        start.ended.wait(timeout_s)  # keep the mesh whole until every agent has stepped
        alive.close()
        start.close()
        for entity in [*tokens, pub, sub]:
            entity.undeclare()
    return report


if __name__ == "__main__":
    ap = agent_parser("one bare-Zenoh real-time agent (internal to realtime.py)")
    ap.add_argument("--coupling", type=json.loads, required=True, help='K change points, JSON [[k, K], …]')
    ap.add_argument("--variant", choices=["drained", "callback"], required=True)
    ap.add_argument("--timeout", type=float, default=120.0)
    a = ap.parse_args()
    assert 0 <= a.index < a.n and 0.0 <= a.phase0 < TWO_PI
    main(a.hub, a.run, a.index, a.n, a.steps, a.dt, a.omega, a.phase0, [tuple(c) for c in a.coupling],
         a.variant, a.timeout)
