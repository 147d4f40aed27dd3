"""What the run's observers — the recorder, the live viewer — take as a participant's message: only what its
receivers would take, so a recording (and any report made from it) holds what the agents used.

A message is admitted when
  1. its key is one the process plan gives a participant (`gridswarm.plan.ProcessPlan`): an agent's family
     channels (a batch only on a batching shard host's key), links, status and checkpoint; the coordinator's
     channels; the recorder's status — anything else is ``unknown_key``;
  2. it is no larger than a genuine message on that key can be (its declared fields at their widest, plus
     `SLACK_BYTES`, never more than the receivers allow) — else ``oversize``;
  3. it passes `gridswarm.security.auth.authentic`: the MAC when the run signs, the wire's checks, ``src`` the
     key's participant — and its type is the key's;
  4. on a state channel, its seq is news: not a seq heard lately (``duplicate``) and inside the sender's seq
     window (`gridswarm.security.seqwindow`: ``replay``, and unsigned ``seq_jump``).
`admit` checks rules 1 to 3 (what was really sent by that participant), `news` rule 4; both raise `Rejected`
with the reason. Rejections of rules 1 and 2 say nothing a receiver could use and
may come by the megabyte, so they are only counted (`kept`); the others are evidence worth keeping.

Not thread-safe: the observer's main thread calls it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from gridswarm import messages
from gridswarm.batch import batch_type
from gridswarm.family import family
from gridswarm.names import COORDINATOR, RECORDER, coord_key, key
from gridswarm.plan import ProcessPlan
from gridswarm.security.auth import authentic, credentials_of
from gridswarm.security.seqwindow import Seq, SeqWindow
from gridswarm.state_board import tick_max_bytes
from gridswarm.wire import MAX_PAYLOAD_BYTES, Drop, Envelope, MessageType, Rejected

if TYPE_CHECKING:
    from gridswarm.config.scenario import Scenario

__all__ = ["SLACK_BYTES", "Admission", "genuine_bytes", "kept"]

SLACK_BYTES = 1024  # fields a participant adds beyond the declared ones (the Arduino bridge's board stamps)
RECENT_SEQS = 8  # per state key: seqs remembered to tell a duplicate
# the widest a declared field of each kind can be, in msgpack bytes (items: per element of an array)
_SCALAR = {"float": 9, "int": 9, "str": 512, "map": 64 * 80, "any": 4096}
_ITEM = {"floats": 9, "ints": 9, "strs": 64}
_ENVELOPE = 128  # v, type, src, seq, t_sim, t_pub and their names
_NOT_KEPT = (Drop.UNKNOWN_KEY, Drop.OVERSIZE)


def genuine_bytes(mt: MessageType, items: int) -> int:
    """An upper bound on a genuine ``mt`` message whose array fields hold ``items`` elements."""
    fields = sum(len(name) + 2 + (_SCALAR.get(f.kind) or 5 + _ITEM[f.kind] * items) for name, f in mt.fields.items())
    return _ENVELOPE + len(mt.name) + fields + SLACK_BYTES


def kept(reason: Drop) -> bool:
    """Whether a payload rejected for ``reason`` is worth keeping verbatim (see the module's rules)."""
    return reason not in _NOT_KEPT


@dataclass(frozen=True)
class _Key:
    """What one key may carry: whose it is, its message types, the largest genuine message, whether seqs count."""

    sender: str
    types: frozenset[str]
    max_bytes: int
    stateful: bool  # a state channel: one message per step, seq = the step


class Admission:
    def __init__(self, scenario: Scenario) -> None:
        fam = family(scenario.run.family)
        pop = fam.population(scenario)
        plan = ProcessPlan.of(scenario, pop.ids)
        self.credentials = credentials_of(scenario)
        self.window = SeqWindow(signed=self.credentials is not None)
        self._recent: dict[str, dict[int, None]] = {}
        run, n = scenario.run.name, pop.n
        batches = plan.batches()
        restart = scenario.faults.on_agent_lost == "restart"
        keys: dict[str, _Key] = {}
        for a in pop.ids:
            for ch, mt in fam.channels.items():
                types, size = {mt.name}, genuine_bytes(mt, n)
                if a in batches:  # a shard host's batch, on its first agent's key
                    bt = batch_type(mt)
                    types.add(bt.name)
                    size = max(size, genuine_bytes(bt, len(batches[a])) + 64 * len(batches[a]))
                keys[key(run, a, ch)] = _Key(a, frozenset(types), min(size, MAX_PAYLOAD_BYTES), True)
            keys[key(run, a, "links")] = _Key(a, frozenset({messages.LINKS.name}), _capped(messages.LINKS, n), False)
            keys[key(run, a, "status")] = _Key(a, frozenset({messages.AGENT_STATUS.name}),
                                               _capped(messages.AGENT_STATUS, n), False)
            if restart:
                keys[key(run, a, "checkpoint")] = _Key(a, frozenset({messages.CHECKPOINT.name}), MAX_PAYLOAD_BYTES,
                                                       False)
        coordinator = {"run": messages.RUN, "ref": messages.REF, "event": messages.EVENT, "status": messages.STATUS,
                       "resume": messages.RESUME, "pace": messages.PACE}
        for ch, mt in coordinator.items():
            limit = MAX_PAYLOAD_BYTES if mt is messages.RESUME else _capped(mt, n)
            keys[coord_key(run, ch)] = _Key(COORDINATOR, frozenset({mt.name}), limit, False)
        keys[coord_key(run, "tick")] = _Key(COORDINATOR, frozenset({messages.TICK.name}),
                                            tick_max_bytes(n, fam.coupled), False)
        keys[key(run, RECORDER, "status")] = _Key(RECORDER, frozenset({messages.RECORDER_STATUS.name}),
                                                  _capped(messages.RECORDER_STATUS, n), False)
        self._keys = keys

    def admit(self, key_expr: str, payload: bytes, mac: bytes | None) -> Envelope:
        """The envelope of a message the key's participant sent (rules 1 to 3); raises `Rejected` with the reason."""
        rule = self._rule(key_expr, payload)
        env = authentic(payload, mac, rule.sender, self.credentials, rule.max_bytes)
        if env.type not in rule.types:
            raise Rejected(Drop.UNKNOWN_TYPE, f"{env.type} on {key_expr}")
        return env

    def signed(self, key_expr: str, payload: bytes, mac: bytes | None) -> None:
        """Rules 1 and 2 and, when the run signs, the MAC — no decoding, for an observer that decodes in bulk
        itself (the live viewer); raises `Rejected` with the reason."""
        rule = self._rule(key_expr, payload)
        if self.credentials is not None and not self.credentials.verify(rule.sender, payload, mac):
            raise Rejected(Drop.BAD_MAC, f"missing or wrong MAC on {key_expr}")

    def _rule(self, key_expr: str, payload: bytes) -> _Key:
        rule = self._keys.get(key_expr)
        if rule is None:
            raise Rejected(Drop.UNKNOWN_KEY, key_expr[:200])
        if len(payload) > rule.max_bytes:
            raise Rejected(Drop.OVERSIZE, f"{len(payload)} bytes > {rule.max_bytes} on {key_expr}")
        return rule

    def news(self, key_expr: str, env: Envelope) -> Seq:
        """Rule 4, for an admitted envelope: raises `Rejected` for a seq a receiver would not take again; returns
        `Seq.RESTART` when the sender's stream moved — confirming the ``seq_jump`` held before it as genuine."""
        if not self._keys[key_expr].stateful:
            return Seq.TAKE
        seq = env.seq
        recent = self._recent.setdefault(key_expr, {})
        if seq in recent:
            raise Rejected(Drop.DUPLICATE, f"seq {seq} on {key_expr}")
        verdict = self.window.admit(key_expr, seq)
        if isinstance(verdict, Drop):
            raise Rejected(verdict, f"seq {seq}, newest {self.window.newest(key_expr)} on {key_expr}")
        if verdict is Seq.RESTART:
            recent.clear()
        recent[seq] = None
        if len(recent) > RECENT_SEQS:
            del recent[next(iter(recent))]
        return verdict


def _capped(mt: MessageType, items: int) -> int:
    return min(genuine_bytes(mt, items), MAX_PAYLOAD_BYTES)
