"""`gridswarm router`: a Zenoh router in a Python process (no zenohd ships on PyPI or Debian).

For runs across hosts: agents in client mode (``bus.mode = "client"``) connect to it; it forwards between them.
"""

from __future__ import annotations

import os
import signal
import threading
import time

from gridswarm.bus import Guard, open_session
from gridswarm.config.scenario import BusConfig


def run_router(
    bus: BusConfig, ready: threading.Event | None = None, guard: Guard | tuple[dict, dict] | None = None,
    exit_at_stop: bool = False,
) -> None:
    """Serve until SIGINT or SIGTERM; ``guard`` = (usrpwd, access_control[, tls]) for an authenticated run.

    ``exit_at_stop`` (the router command's own process): end the process at once rather than close the session.
    A router keeps nothing to save and its clients see its sockets close either way, while a graceful close,
    with every client of the run closing at the same moment, can take seconds on a loaded machine — seconds
    of the little time a stopped swarm has to be gone."""
    # the handler only records: an Event.set() there deadlocks when the signal lands while this thread holds that
    # Event's lock inside its own wait — a router left running after its launcher's SIGKILL, found by CI
    stopped: list[int] = []
    signal.signal(signal.SIGTERM, lambda signum, _frame: stopped.append(signum))
    signal.signal(signal.SIGINT, lambda signum, _frame: stopped.append(signum))
    with open_session(bus, role="router", guard=guard) as session:
        over = " over TLS" if getattr(guard, "tls", None) else ""
        print(f"router {session.zid()} listening on {', '.join(bus.listen or [bus.rendezvous])}{over}", flush=True)
        if ready is not None:
            ready.set()
        while not stopped:
            time.sleep(0.2)
        if exit_at_stop:
            print("router stopped", flush=True)
            os._exit(0)
