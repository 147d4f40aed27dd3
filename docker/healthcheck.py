#!/usr/bin/env python3
"""Container healthcheck: exit 0 when the Zenoh router endpoint accepts a TCP connection, else 1.

The endpoint is the first argument, else ``$GRIDSWARM_ROUTER``, else ``tcp/127.0.0.1:7447``. In the router's
container that is its own listening port (``tcp/router:7447`` resolves to itself); in every other container it
says the bus is reachable from there. Standard library only: it runs every few seconds.
"""

from __future__ import annotations

import os
import socket
import sys

DEFAULT = "tcp/127.0.0.1:7447"


def probe(endpoint: str, timeout_s: float = 2.0) -> str | None:
    """None when ``tcp/host:port`` accepts a connection, else why not."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if proto not in ("tcp", "tls") or not host or not port.isdigit():
        return f"not a tcp/host:port endpoint: {endpoint!r}"
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as exc:
        return f"{endpoint}: {exc.strerror or exc}"
    return None


def main(argv: list[str]) -> int:
    endpoint = argv[1] if len(argv) > 1 else os.environ.get("GRIDSWARM_ROUTER") or DEFAULT
    problem = probe(endpoint)
    print(problem or f"{endpoint}: reachable", file=sys.stderr if problem else sys.stdout)
    return 1 if problem else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
