"""Opening Zenoh sessions from a scenario's `BusConfig`, and closing them on every exit path.

Default: peer mode on loopback with explicit endpoints, multicast scouting and shared memory off. The
coordinator (or the router) listens on the rendezvous endpoint; every other process connects there and learns
the rest by gossip.
``open.return_conditions`` are relaxed so `zenoh.open` returns at once instead of waiting for scouted links;
readiness is established explicitly with liveliness tokens (see `gridswarm.runtime.agent.join`).

A `Login` or `Guard` that carries TLS settings (``security.transport = "tls"``,
`gridswarm.security.tls`) turns every tcp
endpoint of the session into a tls one.
"""

from __future__ import annotations

import contextlib
import json
import random
import socket
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Literal, NamedTuple

import zenoh

from gridswarm.config.scenario import BusConfig
from gridswarm.errors import GridswarmError

Role = Literal["rendezvous", "member", "router"]


class BusError(GridswarmError):
    pass


class Login(NamedTuple):
    """A session's transport identity: its usrpwd login, and its ``transport/link/tls`` settings over TLS."""

    user: str
    password: str
    tls: dict[str, Any] | None = None


class Guard(NamedTuple):
    """The router's gate: who may log in (usrpwd), what each may do (access_control), its TLS listener."""

    usrpwd: dict[str, Any]
    access_control: dict[str, Any]
    tls: dict[str, Any] | None = None


def zenoh_config(
    bus: BusConfig, role: Role, login: Login | tuple[str, str] | None = None,
    guard: Guard | tuple[dict, dict] | None = None,
) -> zenoh.Config:
    """Zenoh config for one participant. ``rendezvous`` listens on the rendezvous endpoint (the coordinator in
    peer mode); ``router`` is `gridswarm router`; ``member`` is everyone else."""
    if bus.json5:
        text = Path(bus.json5).read_text() if Path(bus.json5).is_file() else bus.json5
        try:
            conf = zenoh.Config.from_json5(text)
        except zenoh.ZError as exc:
            raise BusError(f"bus.json5 is not a valid Zenoh config: {exc}") from None
    else:
        conf = zenoh.Config()
    if role == "router":
        mode, listen, connect = "router", bus.listen or [bus.rendezvous], bus.connect or []
    elif bus.mode == "client":
        mode, listen, connect = "client", [], bus.connect or [bus.rendezvous]
    elif role == "rendezvous":
        mode, listen, connect = "peer", bus.listen or [bus.rendezvous], bus.connect or []
    else:
        mode, listen, connect = "peer", bus.listen or ["tcp/127.0.0.1:0"], bus.connect or [bus.rendezvous]
    settings = {
        "mode": mode,
        "listen/endpoints": listen,
        "connect/endpoints": connect,
        "scouting/multicast/enabled": bus.multicast,
        "open/return_conditions/connect_scouted": False,
        "open/return_conditions/declares": False,
    }
    if not bus.json5:
        # Zenoh's shared-memory transport maps a 16 MB pool per process and every peer's pool it receives from;
        # RSS counts each mapping, so at N = 10 000 in 5 hosts it was 45 MB of every host and 140 MB of the
        # coordinator, while lockstep and real time measured no faster with it. A bus.json5 keeps Zenoh's default.
        settings["transport/shared_memory/enabled"] = False
    if bus.lease_ms is not None:
        settings["transport/link/tx/lease"] = bus.lease_ms
    if mode != "router":
        # Members must keep retrying the rendezvous while it comes up.
        settings["connect/exit_on_failure"] = False
    if mode == "client" and bus.connect_timeout_s is not None and conf.get_json("connect/timeout_ms") == "null":
        # A client tries its router once by default (so a refused login fails at once); under Docker Swarm the
        # services start in no order and keep trying.
        settings["connect/timeout_ms"] = round(bus.connect_timeout_s * 1000)
    if login is not None:  # this session's transport identity
        settings["transport/auth/usrpwd"] = {"user": login[0], "password": login[1]}
    if guard is not None:  # the router: who may log in, and what each may do
        settings["transport/auth/usrpwd"], settings["access_control"] = guard[0], guard[1]
    tls = getattr(login, "tls", None) or getattr(guard, "tls", None)
    if tls is not None:  # every link is TLS: its certificate, the run's CA
        settings["transport/link/tls"] = tls
        for ends in ("listen/endpoints", "connect/endpoints"):
            settings[ends] = ["tls/" + e.removeprefix("tcp/") if e.startswith("tcp/") else e for e in settings[ends]]
    for key_path, value in settings.items():
        if mode == "client" and key_path == "listen/endpoints":
            continue
        conf.insert_json5(key_path, json.dumps(value))
    return conf


@contextlib.contextmanager
def open_session(
    bus: BusConfig, role: Role = "member", login: Login | tuple[str, str] | None = None,
    guard: Guard | tuple[dict, dict] | None = None,
) -> Iterator[zenoh.Session]:
    """A session that is closed however the block ends. Undeclare callback subscribers before leaving the
    block (an `Agent`/`Coordinator` does): zenoh-python can hang at interpreter exit otherwise."""
    try:
        session = zenoh.open(zenoh_config(bus, role, login, guard))
    except zenoh.ZError as exc:
        raise BusError(f"cannot open a Zenoh session ({role}, {bus.mode} mode): {exc}") from None
    try:
        yield session
    finally:
        try:
            session.close()
        except zenoh.ZError as exc:  # a session with thousands of declarations can time out closing
            print(f"warning: the Zenoh session did not close cleanly: {exc}", file=sys.stderr)


LISTEN_PORTS_FROM = 10_000  # the rendezvous ports drawn from here to below the kernel's ephemeral ones
_EPHEMERAL = Path("/proc/sys/net/ipv4/ip_local_port_range")
_EPHEMERAL_FROM = 49_152  # IANA's dynamic ports, where the kernel does not say


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """A loopback endpoint with a port free right now (the launcher's rendezvous), drawn at random below the
    kernel's ephemeral range: a port from inside it (``bind(0)``'s) is free only until some other process's
    outgoing connection takes it, before the coordinator listens there — seen in CI as "Address already in
    use". Below the range only another listener that draws the same number can."""
    try:
        top = int(_EPHEMERAL.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        top = _EPHEMERAL_FROM
    draw = random.SystemRandom()
    for _ in range(64):
        port = draw.randrange(LISTEN_PORTS_FROM, max(top, LISTEN_PORTS_FROM + 1))
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((host, port))
            except OSError:
                continue  # taken: draw again
            return f"tcp/{host}:{port}"
    raise BusError(f"no free TCP port on {host} in {LISTEN_PORTS_FROM}–{top - 1} after 64 draws")


def payload_bytes(sample: zenoh.Sample) -> bytes:
    return sample.payload.to_bytes()
