"""Agent-id claims over Zenoh: identical replica processes get distinct ids, one replica more than the pool is
refused, and a dead replica's id goes to the next claimant. Run as a script, this file is the peer program:
``server ENDPOINT RUN IDS...`` serves claims and prints its leases on every change; ``claim ENDPOINT RUN FAMILY``
claims, prints the id, and holds the lease until stdin closes."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable

import pytest

from gridswarm.bus import free_tcp_endpoint, open_session
from gridswarm.claims import (
    REQUEST,
    ClaimError,
    ClaimServer,
    auto_family,
    claim_key,
    claimant_key,
    lease,
)
from gridswarm.config.scenario import BusConfig
from gridswarm.wire import decode, encode

pytestmark = pytest.mark.timeout(120)  # a cap for a loaded machine; ~7 s when quiet

RUN = "claims-test"


def _serve(endpoint: str, run: str, ids: list[str]) -> None:
    with open_session(BusConfig(rendezvous=endpoint), "rendezvous") as session, \
            ClaimServer(session, run, ids) as server:
        shown = None
        while True:  # until the test kills us
            leases = server.leases()
            if leases != shown:
                print(json.dumps(leases), flush=True)
                shown = leases
            time.sleep(0.05)


def _claim(endpoint: str, run: str, family: str) -> None:
    with open_session(BusConfig(rendezvous=endpoint)) as session:
        try:
            with lease(session, run, family, timeout_s=45) as agent:
                print(agent, flush=True)
                sys.stdin.read()  # hold the lease until the test closes our stdin (or kills us)
        except ClaimError as exc:
            print(f"refused: {exc}", flush=True)
            sys.exit(2)


def _peer(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, __file__, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _leases_until(server: subprocess.Popen[str], predicate: Callable[[dict[str, str]], bool],
                  timeout_s: float = 45) -> dict[str, str]:
    deadline = time.monotonic() + timeout_s
    assert server.stdout is not None
    while time.monotonic() < deadline:
        line = server.stdout.readline()
        if not line:
            raise AssertionError(f"the claim server ended: {server.stderr.read() if server.stderr else ''}")
        leases = json.loads(line)
        if predicate(leases):
            return leases
    raise AssertionError("leases never reached the expected state")


def test_auto_ids_name_the_family_to_claim_from() -> None:
    assert auto_family("auto", "kuramoto") == "kuramoto"
    assert auto_family("tcl/auto", "kuramoto") == "tcl"
    assert auto_family("kuramoto/3", "kuramoto") is None
    assert auto_family("kuramoto/automatic", "kuramoto") is None


def test_replica_processes_get_distinct_ids_and_a_dead_replicas_id_is_claimed_again() -> None:
    endpoint = free_tcp_endpoint()
    pool = ["kuramoto/1", "kuramoto/2", "kuramoto/3"]
    server = _peer("server", endpoint, RUN, *pool)
    claimants = [_peer("claim", endpoint, RUN, "kuramoto") for _ in pool]
    extra = None
    try:
        assert all(c.stdout is not None for c in claimants)
        got = [c.stdout.readline().strip() for c in claimants]  # type: ignore[union-attr]
        assert sorted(got) == pool, got
        _leases_until(server, lambda leases: sorted(leases) == pool)

        extra = _peer("claim", endpoint, RUN, "kuramoto")  # a fourth replica for three agents
        out, _ = extra.communicate(timeout=60)
        assert extra.returncode == 2 and "exhausted" in out, out

        victim = claimants[got.index("kuramoto/2")]
        victim.kill()
        victim.wait()
        _leases_until(server, lambda leases: "kuramoto/2" not in leases)  # its token went with it
        restarted = _peer("claim", endpoint, RUN, "kuramoto")
        claimants.append(restarted)
        assert restarted.stdout is not None and restarted.stdout.readline().strip() == "kuramoto/2"
    finally:
        for proc in [*claimants, server, *([extra] if extra else [])]:
            if proc.poll() is None:
                proc.kill()
            proc.wait()


def test_a_retried_claim_keeps_its_id_and_bad_requests_are_refused_not_raised() -> None:
    bus = BusConfig(rendezvous=free_tcp_endpoint())
    with open_session(bus, "rendezvous") as s0, ClaimServer(s0, RUN, ["kuramoto/1", "kuramoto/2"]) as server, \
            open_session(bus) as s1:
        with lease(s1, RUN, "kuramoto", timeout_s=10) as first:
            claimant = server.leases()[first]
            again = encode(REQUEST.name, f"claimant/{claimant}", 0, 0.0, {"family": "kuramoto"})
            replies = list(s1.get(claim_key(RUN, "kuramoto"), payload=again, timeout=5))
            assert [decode(r.ok.payload.to_bytes()).body["id"] for r in replies if r.ok] == [first]
            garbage = list(s1.get(claim_key(RUN, "kuramoto"), payload=b"\xc1not msgpack", timeout=5))
            assert [decode(r.err.payload.to_bytes()).body["code"] for r in garbage if r.err] == ["bad_request"]
            with pytest.raises(ClaimError, match="unknown_family"), lease(s1, RUN, "tcl", timeout_s=5, slot=1):
                pass
        deadline = time.monotonic() + 10
        while server.leases() and time.monotonic() < deadline:  # the token's withdrawal travels like any message
            time.sleep(0.02)
        assert server.leases() == {}  # leaving the block withdrew the token, and with it the lease
        # A query from a claimant whose token the server never saw is refused with a retry code, then times out.
        token_less = encode(REQUEST.name, "claimant/ghost_0", 0, 0.0, {"family": "kuramoto"})
        replies = list(s1.get(claim_key(RUN, "kuramoto"), payload=token_less, timeout=5))
        assert [decode(r.err.payload.to_bytes()).body["code"] for r in replies if r.err] == ["unknown_claimant"]
        assert claimant_key(RUN, "ghost_0") == f"gs/{RUN}/claimant/ghost_0"


if __name__ == "__main__":
    role, endpoint, run, *rest = sys.argv[1:]
    if role == "server":
        _serve(endpoint, run, rest)
    else:
        _claim(endpoint, run, rest[0])
