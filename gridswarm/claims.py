"""Distinct agent ids for identical replicas, claimed from the coordinator through a Zenoh queryable.

``docker compose up --scale kuramoto=6`` starts six containers with the same command and environment and no
replica index, so each one starts as ``gridswarm agent --id kuramoto/auto`` and asks the coordinator for an id:

  1. the claimant declares a liveliness token ``gs/<run>/claimant/<zid>`` — its lease;
  2. it queries ``gs/<run>/coord/claim/<family>`` with a ``claim.request`` envelope from ``claimant/<zid>``;
  3. the server answers ``claim.grant`` with the lowest free id of the family, or the id this claimant already
     holds (a retried query gets the same answer), or a ``claim.refused`` error reply: ``unknown_claimant``
     (its token has not arrived yet — retry), ``exhausted`` (more replicas than agents) or ``unknown_family``;
  4. the lease ends when the token goes (the process ends, crashes or loses its link): the id is free again, and
     a restarted replica gets it back.

Declarations travel in order on a link, so a server normally sees the token before the query that follows it.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterable, Iterator, Sequence

import zenoh

from gridswarm.config.scenario import Scenario
from gridswarm.errors import GridswarmError
from gridswarm.family import family
from gridswarm.names import COORDINATOR, ROOT, coord_key, family_of
from gridswarm.wire import Field, MessageType, Rejected, decode, encode, register_all

AUTO = "auto"
RETRY_S = 0.2  # between queries while no server answers or the server has not seen our token yet

REQUEST = MessageType("claim.request", {"family": Field("str")}, "A replica asks for an agent id of a family.")
GRANT = MessageType(
    "claim.grant", {"id": Field("str"), "claimant": Field("str")}, "The id leased to a claimant until its token goes."
)
REFUSED = MessageType(
    "claim.refused",
    {"code": Field("str", doc="unknown_claimant | exhausted | unknown_family | bad_request"), "detail": Field("str")},
    "Why no id was granted; only unknown_claimant is worth a retry.",
)
register_all([REQUEST, GRANT, REFUSED])


class ClaimError(GridswarmError):
    """No agent id could be claimed."""


class ClaimRefused(GridswarmError):
    """The server's reason for not granting an id (sent to the claimant as a ``claim.refused`` reply)."""

    def __init__(self, code: str, detail: str) -> None:
        super().__init__(f"claim refused ({code}): {detail}")
        self.code = code
        self.detail = detail


def claim_key(run: str, family_name: str) -> str:
    return f"{coord_key(run, 'claim')}/{family_name}"


def claimant_key(run: str, claimant: str) -> str:
    """Liveliness key of a claimant's lease; ``claimant`` is ``<session zid>_<slot>``."""
    return f"{ROOT}/{run}/claimant/{claimant}"


def auto_family(agent_id: str, default_family: str) -> str | None:
    """The family to claim from when ``agent_id`` asks for one (``auto`` or ``<family>/auto``), else None."""
    if agent_id == AUTO:
        return default_family
    fam, _, index = agent_id.partition("/")
    return fam if index == AUTO else None


class ClaimServer:
    """Leases the ids of a population to claimants (the coordinator runs one). Use as a context manager."""

    def __init__(self, session: zenoh.Session, run: str, ids: Iterable[str]) -> None:
        self.session = session
        self.run = run
        self.pool: dict[str, list[str]] = {}
        for agent in ids:
            self.pool.setdefault(family_of(agent), []).append(agent)
        self._leases: dict[str, str] = {}  # agent id → claimant
        self._live: set[str] = set()
        self._lock = threading.Lock()

    @classmethod
    def for_scenario(cls, session: zenoh.Session, scenario: Scenario) -> ClaimServer:
        return cls(session, scenario.run.name, family(scenario.run.family).population(scenario).ids)

    def __enter__(self) -> ClaimServer:
        self._tokens = self.session.liveliness().declare_subscriber(
            claimant_key(self.run, "*"), self._on_token, history=True
        )
        self._queryable = self.session.declare_queryable(claim_key(self.run, "*"), self._on_query)
        return self

    def __exit__(self, *exc: object) -> None:
        self._queryable.undeclare()
        self._tokens.undeclare()

    def _on_token(self, sample: zenoh.Sample) -> None:
        claimant = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._live.add(claimant)
                return
            self._live.discard(claimant)
            for agent in [a for a, c in self._leases.items() if c == claimant]:
                del self._leases[agent]

    def leases(self) -> dict[str, str]:
        """Agent id → claimant, now."""
        with self._lock:
            return dict(self._leases)

    def grant(self, claimant: str, family_name: str) -> str:
        """The id leased to ``claimant``: the one it holds, else the lowest free one; raises `ClaimRefused`."""
        with self._lock:
            if family_name not in self.pool:
                raise ClaimRefused("unknown_family", f"{family_name!r}; this run has {', '.join(self.pool)}")
            if claimant not in self._live:
                raise ClaimRefused("unknown_claimant", f"no lease token from {claimant} yet")
            held = [a for a, c in self._leases.items() if c == claimant and family_of(a) == family_name]
            if held:
                agent = held[0]
            else:
                free = [a for a in self.pool[family_name] if a not in self._leases]
                if not free:
                    n = len(self.pool[family_name])
                    raise ClaimRefused("exhausted", f"all {n} {family_name} ids are leased; more replicas than agents")
                agent = free[0]
                self._leases[agent] = claimant
            return agent

    def _on_query(self, query: zenoh.Query) -> None:
        family_name = str(query.key_expr).rsplit("/", 1)[-1]
        try:
            if query.payload is None:
                raise ClaimRefused("bad_request", "no payload")
            env = decode(query.payload.to_bytes())
            if env.type != REQUEST.name or env.body["family"] != family_name or not env.src.startswith("claimant/"):
                raise ClaimRefused("bad_request", f"{env.type} from {env.src}")
            claimant = env.src.removeprefix("claimant/")
            agent = self.grant(claimant, family_name)
        except Rejected as exc:
            query.reply_err(encode(REFUSED.name, COORDINATOR, 0, 0.0, {"code": "bad_request", "detail": str(exc)}))
            return
        except ClaimRefused as exc:
            query.reply_err(encode(REFUSED.name, COORDINATOR, 0, 0.0, {"code": exc.code, "detail": exc.detail}))
            return
        body = {"id": agent, "claimant": claimant}
        query.reply(claim_key(self.run, family_name), encode(GRANT.name, COORDINATOR, 0, 0.0, body))


def _ask(session: zenoh.Session, run: str, family_name: str, claimant: str, timeout_s: float) -> str:
    """Query until granted; retry while nobody answers or the server has not seen our token."""
    request = encode(REQUEST.name, f"claimant/{claimant}", 0, 0.0, {"family": family_name})
    deadline = time.monotonic() + timeout_s
    last = "no claim server answered (is the coordinator up?)"
    while time.monotonic() < deadline:
        for reply in session.get(claim_key(run, family_name), payload=request, timeout=max(0.5, RETRY_S * 5)):
            if reply.ok is not None:
                try:
                    env = decode(reply.ok.payload.to_bytes())
                except Rejected as exc:
                    last = f"unreadable grant: {exc}"
                    continue
                if env.type == GRANT.name and env.body["claimant"] == claimant:
                    return str(env.body["id"])
                last = f"unexpected reply {env.type}"
                continue
            try:
                env = decode(reply.err.payload.to_bytes())
            except Rejected as exc:
                last = f"unreadable refusal: {exc}"
                continue
            code, detail = env.body["code"], env.body["detail"]
            if code != "unknown_claimant":
                raise ClaimError(f"no {family_name} id for this replica: {code}: {detail}")
            last = detail
        time.sleep(RETRY_S)
    raise ClaimError(f"no {family_name} id within {timeout_s:g} s: {last}")


@contextlib.contextmanager
def lease(session: zenoh.Session, run: str, family_name: str, timeout_s: float, slot: int = 0) -> Iterator[str]:
    """Claim an id of ``family_name`` and hold it for the block (the session must stay open as long).

    The claimant is ``<zid>_<slot>``: one session may hold several leases (a shard host), one per slot."""
    claimant = f"{session.zid()}_{slot}"
    token = session.liveliness().declare_token(claimant_key(run, claimant))
    try:
        yield _ask(session, run, family_name, claimant, timeout_s)
    finally:
        token.undeclare()


@contextlib.contextmanager
def claimed_ids(scenario: Scenario, requested: Sequence[str]) -> Iterator[list[str]]:
    """``requested`` with every ``auto`` / ``<family>/auto`` replaced by a claimed id, held for the block.

    Explicit ids pass through untouched and open no session; claims use a session of their own on the
    scenario's bus, waiting up to ``timing.join_timeout_s`` for the coordinator.
    """
    wanted = [auto_family(a, scenario.run.family) for a in requested]
    if all(w is None for w in wanted):
        yield list(requested)
        return
    from gridswarm.bus import open_session

    timeout = scenario.timing.join_timeout_s
    with open_session(scenario.bus) as session, contextlib.ExitStack() as held:
        ids = [a if w is None else held.enter_context(lease(session, scenario.run.name, w, timeout, slot))
               for slot, (a, w) in enumerate(zip(requested, wanted, strict=True))]
        yield ids
