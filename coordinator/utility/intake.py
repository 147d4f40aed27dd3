"""The states as they arrive: every agent's newest published fields, columnar, and the lockstep barrier on them.

One column per agent (population order) and channel: the newest ``seq``, its publisher's stamp ``t_pub`` and
each float field's value — the *latest* values, which the family's utility, the state board and a resume read.
A state not newer than its agent's newest is a duplicate or a replay: counted, not applied (on the state board
the coordinator is every state's only receiver, so it is the one to tell). Unsigned, a seq must also pass the
sender's seq window (`gridswarm.security.seqwindow`) and, in lockstep, not be ahead of the step the barrier
waits for — no genuine state can be — so one forged seq cannot make the genuine ones look old. A batch is
taken only on the key of a batching shard host of the process plan (`gridswarm.plan.ProcessPlan.batches`), for
exactly its agents.

The barrier counts the (channel, agent) states of step k still to come and calls ``on_complete`` once, when the
last one arrives — not on each of the N (a thread switch per message is what a hub cannot afford). Agents it is
told to excuse (the lost) are not waited for.

Threads: `on_state`, `decoded` and `count` run on Zenoh's callback threads, several at once (one per
subscriber); the barrier (`expect`, `excuse`, `complete`, `late`) and the readers (`latest`, `board`,
`seq_range`, `behind`, `published_lag`) on whichever thread asks, the driver's mostly. One lock guards every
array; nothing is called while it is held (``on_complete`` runs after it is released).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from gridswarm.batch import BATCH_SUFFIX, batch_type, unbatch
from gridswarm.names import split_key
from gridswarm.security.auth import authentic
from gridswarm.security.seqwindow import NOTHING, Seq, judge
from gridswarm.state_board import board_entry
from gridswarm.wire import Drop, DropCounter, Envelope, MessageType, Rejected

if TYPE_CHECKING:
    from gridswarm.security.auth import Credentials

Latest = dict[str, dict[str, np.ndarray]]  # channel → float field → (N,) newest values


class Intake:
    def __init__(self, ids: Sequence[str], channels: Mapping[str, MessageType],
                 batches: Mapping[str, Sequence[str]], credentials: Credentials | None,
                 on_complete: Callable[[], None] = lambda: None) -> None:
        """``channels``: the family's, by channel name; ``batches``: shard host (its first agent) → the agents
        its batches carry; ``on_complete``: the barrier's last awaited state has arrived."""
        self.ids = tuple(ids)
        self.columns = {a: j for j, a in enumerate(self.ids)}
        n = len(self.ids)
        self._fields = {ch: tuple(f for f, spec in mt.fields.items() if spec.kind == "float")
                        for ch, mt in channels.items()}
        self._channel_of_type = {mt.name: ch for ch, mt in channels.items()}
        self._channel_of_type |= {batch_type(mt).name: ch for ch, mt in channels.items()}
        self._batches = {a: tuple(ids) for a, ids in batches.items()}
        self._credentials = credentials
        self._on_complete = on_complete
        self._lock = threading.Lock()
        self._values: Latest = {ch: {f: np.zeros(n) for f in fields} for ch, fields in self._fields.items()}
        self._seq = {ch: np.full(n, NOTHING, dtype=np.int64) for ch in channels}
        self._held = {ch: np.full(n, NOTHING, dtype=np.int64) for ch in channels}  # seq windows (unsigned)
        self._taken = np.zeros(n, dtype=np.int64)  # states applied, per agent (what the coordinator saw of it)
        self._t_pub = {ch: np.zeros(n, dtype=np.int64) for ch in channels}
        self._drops = DropCounter()
        self._excused = np.zeros(n, dtype=bool)
        self._k = -1  # the step the barrier waits for
        self._pending = 0  # its (channel, agent) states still to come

    # -- intake (Zenoh callback threads) --------------------------------------------------------------------
    def decoded(self, key: str, payload: bytes, mac: bytes | None,
                source: str | None = None) -> tuple[str, Envelope] | None:
        """(sender, envelope) of a sample on an agent's key — or on ``source``'s, for a participant that is no
        agent (the recorder); a rejected sample is counted and gives None."""
        if source is None:
            parts = split_key(key)
            source = parts[1] if parts else key
            known = source in self.columns
        else:
            known = True
        try:
            if not known:
                raise Rejected(Drop.UNKNOWN_SOURCE, source)
            return source, authentic(payload, mac, source, self._credentials)
        except Rejected as exc:
            self.count(source, exc)
            return None

    def count(self, source: str, exc: Rejected) -> None:
        """A rejected message, counted against its sender."""
        with self._lock:
            self._drops.count(source, exc.reason, exc.detail)

    def on_state(self, key: str, payload: bytes, mac: bytes | None) -> None:
        """A state (or a shard's batch of states) on a family channel."""
        got = self.decoded(key, payload, mac)
        if got is None:
            return
        source, env = got
        ch = self._channel_of_type.get(env.type)
        try:
            if ch is None:
                raise Rejected(Drop.UNKNOWN_TYPE, env.type)
            entries = self._entries(source, env, self._fields[ch])
        except Rejected as exc:
            self.count(source, exc)
            return
        with self._lock:
            completed = self._apply(ch, env, entries)
        if completed:
            self._on_complete()

    def _entries(self, source: str, env: Envelope, fields: Sequence[str]) -> list[tuple[str, tuple]]:
        if not env.type.endswith(BATCH_SUFFIX):
            return [(source, tuple(env.body[f] for f in fields))]
        if source not in self._batches:
            raise Rejected(Drop.SRC_MISMATCH, f"{source} sends batches but leads no shard")
        return unbatch(env.body, fields, self._batches[source])

    def _apply(self, ch: str, env: Envelope, entries: list[tuple[str, tuple]]) -> bool:
        """With the lock held: newer states in, older ones counted; True if the barrier's last one came."""
        seq, held, t_pub, values = self._seq[ch], self._held[ch], self._t_pub[ch], self._values[ch]
        was_pending = self._pending > 0
        horizon = self._k if self._k >= 0 else None  # lockstep: the step the barrier waits for
        restarted = False
        for agent, body in entries:
            j = self.columns[agent]
            verdict, _, held[j] = judge(env.seq, int(seq[j]), int(held[j]), self._credentials is not None, horizon)
            if isinstance(verdict, Drop):
                self._drops.count(agent, verdict, f"seq {env.seq} after {seq[j]}")
                continue
            if verdict is Seq.TAKE and env.seq <= seq[j]:
                reason = Drop.DUPLICATE if env.seq == seq[j] else Drop.REPLAY
                self._drops.count(agent, reason, f"seq {env.seq} after {seq[j]}")
                continue
            restarted |= verdict is Seq.RESTART
            if seq[j] < self._k <= env.seq and not self._excused[j]:
                self._pending -= 1
            seq[j] = env.seq
            t_pub[j] = env.t_pub
            self._taken[j] += 1
            for f, v in zip(values, body, strict=True):
                values[f][j] = v
        if restarted:  # a stream that moved back may owe the barrier a state again
            self._recount()
        return was_pending and self._pending <= 0

    # -- the barrier ------------------------------------------------------------------------------------------
    def expect(self, k: int) -> None:
        """Before tick k goes out: the barrier now waits for every unexcused agent's states of step k."""
        with self._lock:
            self._k = k
            self._recount()

    def excuse(self, agents: Iterable[str]) -> None:
        """The agents the barrier no longer waits for (the lost: all of them, each time); others are ignored."""
        excused = np.zeros(len(self.ids), dtype=bool)
        excused[[self.columns[a] for a in agents if a in self.columns]] = True
        with self._lock:
            if not np.array_equal(excused, self._excused):
                self._excused = excused
                self._recount()

    def _recount(self) -> None:
        self._pending = sum(int(((s < self._k) & ~self._excused).sum()) for s in self._seq.values())

    def complete(self) -> bool:
        """Every unexcused agent's states of the awaited step are in."""
        with self._lock:
            return self._pending <= 0

    def late(self) -> list[str]:
        """The unexcused agents whose states of the awaited step are not all in."""
        with self._lock:
            behind = self._behind(self._k) & ~self._excused
        return [a for a, late in zip(self.ids, behind, strict=True) if late]

    # -- readers ----------------------------------------------------------------------------------------------
    def behind(self, k: int) -> np.ndarray:
        """Per column: some channel's newest state is older than step k."""
        with self._lock:
            return self._behind(k)

    def _behind(self, k: int) -> np.ndarray:
        return np.min(np.stack(list(self._seq.values())), axis=0) < k

    def published_lag(self, epoch_s: float, period_s: float) -> np.ndarray:
        """Real time, per column: how long after its step was due (``epoch_s + seq · period_s``) the newest state
        was published, s, by the sender's own stamp — so a link that is down makes no agent look late; 0 before
        its first state."""
        with self._lock:
            lags = [np.where(seq >= 0, t_pub / 1e9 - (epoch_s + seq * period_s), 0.0)
                    for seq, t_pub in zip(self._seq.values(), self._t_pub.values(), strict=True)]
        return np.max(np.stack(lags), axis=0)

    def seq_range(self, columns: np.ndarray) -> tuple[int, int]:
        """The oldest and the newest step of these agents' newest states, over every channel."""
        with self._lock:
            return (int(min(s[columns].min() for s in self._seq.values())),
                    int(max(s[columns].max() for s in self._seq.values())))

    def latest(self) -> Latest:
        """A copy of every agent's newest float fields."""
        with self._lock:
            return {ch: {f: v.copy() for f, v in fields.items()} for ch, fields in self._values.items()}

    def board(self, coupled: Mapping[str, Sequence[str]]) -> dict[str, Any]:
        """The coupled fields of every agent as they stand, as a tick's state board (`board_entry` per channel)."""
        with self._lock:
            return {ch: board_entry(self._seq[ch], self._t_pub[ch], {f: self._values[ch][f] for f in fields})
                    for ch, fields in coupled.items() if fields}

    def taken(self) -> dict[str, tuple[int, int]]:
        """Per agent heard from: (states applied, the step of its newest) — what the coordinator saw of it."""
        with self._lock:
            newest = np.max(np.stack(list(self._seq.values())), axis=0)
            return {a: (int(self._taken[j]), int(newest[j])) for a, j in self.columns.items() if self._taken[j]}

    def dropped(self) -> dict[str, int]:
        """Rejected messages by reason."""
        with self._lock:
            return self._drops.by_reason()
