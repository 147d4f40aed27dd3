"""`gridswarm router`: a Zenoh router in a Python process (no zenohd ships on PyPI or Debian).

For runs across hosts: agents in client mode (``bus.mode = "client"``) connect to it; it forwards between them.
"""

from __future__ import annotations

import os
import threading

from gridswarm.bus import Guard, open_session
from gridswarm.config.scenario import BusConfig
from gridswarm.lifeline import record_stops, until_stopped


def run_router(
    bus: BusConfig, ready: threading.Event | None = None, guard: Guard | tuple[dict, dict] | None = None,
    exit_at_stop: bool = False,
) -> None:
    """Serve until SIGINT or SIGTERM; ``guard`` = (usrpwd, access_control[, tls]) for an authenticated run.

    ``exit_at_stop`` (the router command's own process): end the process at once rather than close the session.
    A router keeps nothing to save and its clients see its sockets close either way, while a graceful close,
    with every client of the run closing at the same moment, can take seconds on a loaded machine — seconds
    of the little time a stopped swarm has to be gone."""
    stops = record_stops()
    with open_session(bus, role="router", guard=guard) as session:
        over = " over TLS" if getattr(guard, "tls", None) else ""
        print(f"router {session.zid()} listening on {', '.join(bus.listen or [bus.rendezvous])}{over}", flush=True)
        if ready is not None:
            ready.set()
        until_stopped(stops)
        if exit_at_stop:
            print("router stopped", flush=True)
            os._exit(0)
