"""The states as they arrive: every agent's newest published fields, columnar, and the lockstep barrier on them.

One column per agent (population order) and channel: the newest ``seq``, its publisher's stamp ``t_pub`` and
each float field's value — the *latest* values, which the family's utility, the state board and a resume read.
A state not newer than its agent's newest is a duplicate or a replay: counted, not applied (on the state board
the coordinator is every state's only receiver, so it is the one to tell). Unsigned, a seq must also pass the
sender's seq window (`gridswarm.security.seqwindow`) and, in lockstep, not be ahead of the step the barrier
waits for — no genuine state can be — so one forged seq cannot make the genuine ones look old. A batch is
taken only on the key of a batching shard host of the process plan (`gridswarm.plan.ProcessPlan.batches`), for
exactly its agents.

A sample is only queued where it arrives; the states are decoded and applied in bursts, as columns (`_flush`):
whoever reads the intake or the barrier first takes in what has arrived, so nothing read is ever stale. Per
sample, a Zenoh callback thread then costs a queue append instead of a decode, a seq judgement and a dozen
numpy scalar writes — at N = 64 one process receives 64 of them a step, on cores the agents need.

The barrier counts the (channel, agent) states of step k still to come. ``on_complete`` is the driver's
wake-up: called once the samples queued since the last burst could complete the barrier (as many as it still
awaits; a shard's batch counts for its agents), or when a burst did complete it — not on each of the N (a
thread switch per message is what a hub cannot afford). Agents it is told to excuse (the lost) are not waited
for.

Threads: `on_state`, `decoded` and `count` run on Zenoh's callback threads, several at once (one per
subscriber); the barrier (`expect`, `excuse`, `complete`, `late`) and the readers (`latest`, `board`,
`seq_range`, `behind`, `published_lag`) on whichever thread asks, the driver's mostly. One lock guards the
queue and every array, one more keeps bursts in arrival order; nothing is called while either is held
(``on_complete`` runs after they are released).
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from gridswarm.batch import BATCH_SUFFIX, batch_type, unbatch
from gridswarm.names import split_key
from gridswarm.security.auth import authentic
from gridswarm.security.seqwindow import NOTHING, Seq, judge
from gridswarm.state_board import board_entry
from gridswarm.wire import MAX_PAYLOAD_BYTES, REFUSED, Drop, DropCounter, Envelope, MessageType, Rejected, typed_decoder

if TYPE_CHECKING:
    from gridswarm.security.auth import Credentials

Latest = dict[str, dict[str, np.ndarray]]  # channel → float field → (N,) newest values
Burst = dict[str, list[tuple[int, int, int, tuple]]]  # channel → (column, seq, t_pub, float fields), as they came


class Intake:
    def __init__(self, ids: Sequence[str], channels: Mapping[str, MessageType],
                 batches: Mapping[str, Sequence[str]], credentials: Credentials | None,
                 on_complete: Callable[[], None] = lambda: None) -> None:
        """``channels``: the family's, by channel name; ``batches``: shard host (its first agent) → the agents
        its batches carry; ``on_complete``: the barrier may be complete (see the module's docstring)."""
        self.ids = tuple(ids)
        self.columns = {a: j for j, a in enumerate(self.ids)}
        n = len(self.ids)
        self._fields = {ch: tuple(f for f, spec in mt.fields.items() if spec.kind == "float")
                        for ch, mt in channels.items()}
        self._channel_of_type = {mt.name: ch for ch, mt in channels.items()}
        self._channel_of_type |= {batch_type(mt).name: ch for ch, mt in channels.items()}
        self._batches = {a: tuple(ids) for a, ids in batches.items()}
        self._credentials = credentials
        # unsigned, a genuine state is decoded straight into its type's struct: no envelope or body dict built;
        # whatever that refuses (and a shard's batch) takes `decoded`, which names the reason
        self._typed = {} if credentials is not None else {
            ch: decoder for ch, mt in channels.items() if (decoder := typed_decoder(mt.name)) is not None}
        self._on_complete = on_complete
        self._lock = threading.Lock()
        self._values: Latest = {ch: {f: np.zeros(n) for f in fields} for ch, fields in self._fields.items()}
        self._seq = {ch: np.full(n, NOTHING, dtype=np.int64) for ch in channels}
        self._held = {ch: np.full(n, NOTHING, dtype=np.int64) for ch in channels}  # seq windows (unsigned)
        self._taken = np.zeros(n, dtype=np.int64)  # states applied, per agent (what the coordinator saw of it)
        self._t_pub = {ch: np.zeros(n, dtype=np.int64) for ch in channels}
        self._drops = DropCounter()
        self._excused = np.zeros(n, dtype=bool)
        self._excused_columns: set[int] = set()  # the same agents, as a set: what `excuse` compares
        self._k = -1  # the step the barrier waits for
        self._pending = 0  # its (channel, agent) states still to come
        self._queue: list[tuple[str, bytes, bytes | None]] = []  # samples not yet taken in (key, payload, MAC)
        self._queued_states = 0  # the states they may carry
        self._queue_cap = 4 * n + 256
        self._woken = False  # on_complete was called for the queue as it stands
        self._bursts = threading.Lock()  # one burst at a time, so they apply in arrival order

    # -- intake (Zenoh callback threads) --------------------------------------------------------------------
    def decoded(self, key: str, payload: bytes, mac: bytes | None, source: str | None = None,
                counted: list[tuple[str, Rejected]] | None = None) -> tuple[str, Envelope] | None:
        """(sender, envelope) of a sample on an agent's key — or on ``source``'s, for a participant that is no
        agent (the recorder); a rejected sample gives None, and is counted (or put on ``counted``, for a burst
        that counts its rejections under the lock it holds anyway)."""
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
            if counted is None:
                self.count(source, exc)
            else:
                counted.append((source, exc))
            return None

    def count(self, source: str, exc: Rejected) -> None:
        """A rejected message, counted against its sender."""
        with self._lock:
            self._drops.count(source, exc.reason, exc.detail)

    def on_state(self, key: str, payload: bytes, mac: bytes | None) -> None:
        """A state (or a shard's batch of states) on a family channel: queued for the next burst."""
        carried = self._carried(key) if self._batches else 1
        with self._lock:
            self._queue.append((key, payload, mac))
            self._queued_states += carried
            wake = 0 < self._pending <= self._queued_states and not self._woken
            self._woken |= wake
            full = len(self._queue) >= self._queue_cap
        if full:  # nobody has read for a while (real time between the driver's looks): take them in here
            self._flush()
        elif wake:
            self._on_complete()

    def _carried(self, key: str) -> int:
        """How many states a sample on ``key`` may carry: a shard host's batch, its whole shard."""
        parts = split_key(key)
        return len(self._batches.get(parts[1], ())) if parts and parts[1] in self._batches else 1

    def _flush(self) -> None:
        """Take in every queued sample, in arrival order, a burst at a time (samples keep coming meanwhile)."""
        unannounced = False  # a burst completed the barrier and no wake-up told of its samples yet
        with self._bursts:
            while True:
                with self._lock:
                    queue, announced = self._queue, self._woken
                    self._queue, self._queued_states, self._woken = [], 0, False
                if not queue:
                    break
                burst, rejected = self._decode(queue)
                with self._lock:
                    for source, exc in rejected:
                        self._drops.count(source, exc.reason, exc.detail)
                    unannounced |= self._take(burst) and not announced
        if unannounced:
            self._on_complete()

    def _decode(self, queue: list[tuple[str, bytes, bytes | None]]) -> tuple[Burst, list[tuple[str, Rejected]]]:
        """The queued samples' states, per channel as (column, seq, t_pub, float fields) rows; the rejected."""
        burst: Burst = {ch: [] for ch in self._fields}
        rejected: list[tuple[str, Rejected]] = []
        for key, payload, mac in queue:
            if self._typed and (row := self._typed_row(key, payload)) is not None:
                burst[row[0]].append(row[1])
                continue
            got = self.decoded(key, payload, mac, counted=rejected)
            if got is None:
                continue
            source, env = got
            try:
                ch = self._channel_of_type.get(env.type)
                if ch is None:
                    raise Rejected(Drop.UNKNOWN_TYPE, env.type)
                burst[ch] += [(self.columns[agent], env.seq, env.t_pub, body) for agent, body in
                              self._entries(source, env, self._fields[ch])]
            except Rejected as exc:
                rejected.append((source, exc))
        return burst, rejected

    def _typed_row(self, key: str, payload: bytes) -> tuple[str, tuple[int, int, int, tuple]] | None:
        """(channel, burst row) of a genuine state on its own agent's key; None: `decoded` decides."""
        parts = split_key(key)
        decoder = self._typed.get(parts[2]) if parts is not None else None
        if decoder is None or len(payload) > MAX_PAYLOAD_BYTES:
            return None
        try:
            env = decoder.decode(payload)
        except REFUSED:
            return None
        column = self.columns.get(env.src)
        if column is None or env.src != parts[1]:
            return None
        body = env.body
        return parts[2], (column, env.seq, env.t_pub, tuple(getattr(body, f) for f in self._fields[parts[2]]))

    def _entries(self, source: str, env: Envelope, fields: Sequence[str]) -> list[tuple[str, tuple]]:
        if not env.type.endswith(BATCH_SUFFIX):
            return [(source, tuple(env.body[f] for f in fields))]
        if source not in self._batches:
            raise Rejected(Drop.SRC_MISMATCH, f"{source} sends batches but leads no shard")
        return unbatch(env.body, fields, self._batches[source])

    def _take(self, burst: Burst) -> bool:
        """With the lock held: a burst in, in rounds of distinct agents (an agent's second state of the burst in
        the second round, …, so each agent's states stay in order); True if the barrier's last awaited came."""
        was_pending = self._pending > 0
        restarted = False
        for ch, rows in burst.items():
            if len({j for j, *_ in rows}) == len(rows):  # the usual burst: one state per agent
                rounds = [rows] if rows else []
            else:
                rounds, seen = [], Counter()
                for row in rows:
                    if seen[row[0]] == len(rounds):
                        rounds.append([])
                    rounds[seen[row[0]]].append(row)
                    seen[row[0]] += 1
            for chunk in rounds:
                restarted |= self._take_columns(ch, *zip(*chunk, strict=True))
        if restarted:  # a stream that moved back may owe the barrier a state again
            self._recount()
        return was_pending and self._pending <= 0

    def _take_columns(self, ch: str, cols: tuple[int, ...], seqs: tuple[int, ...], t_pubs: tuple[int, ...],
                      bodies: tuple[tuple, ...]) -> bool:
        """With the lock held: one state each of distinct agents (columns ``cols``) — newer ones in, the rest
        counted; True if an agent's stream restarted (`Seq.RESTART`)."""
        seq, held = self._seq[ch], self._held[ch]
        horizon = self._k if self._k >= 0 else None  # lockstep: the step the barrier waits for
        signed = self._credentials is not None
        j = np.fromiter(cols, dtype=np.intp, count=len(cols))
        newest = seq[j].tolist()
        restarted, kept = False, None
        # nearly every state is its sender's next step: `judge` takes each such one, its window held as it was,
        # so none is judged alone (this is the barrier's critical path, paid every step)
        if not all(s == n + 1 for s, n in zip(seqs, newest, strict=True)) or (horizon is not None and
                                                                             max(seqs) > horizon):
            verdicts = [judge(s, n, h, signed, horizon)
                        for s, n, h in zip(seqs, newest, held[j].tolist(), strict=True)]
            held[j] = [h for _, _, h in verdicts]
            keep = [True] * len(cols)
            for i, ((verdict, _, _), s, n) in enumerate(zip(verdicts, seqs, newest, strict=True)):
                if isinstance(verdict, Drop):
                    self._drops.count(self.ids[cols[i]], verdict, f"seq {s} after {n}")
                    keep[i] = False
                elif verdict is Seq.TAKE and s <= n:
                    reason = Drop.DUPLICATE if s == n else Drop.REPLAY
                    self._drops.count(self.ids[cols[i]], reason, f"seq {s} after {n}")
                    keep[i] = False
                else:
                    restarted |= verdict is Seq.RESTART
            if not any(keep):
                return restarted
            kept = None if all(keep) else np.array(keep)
        new = np.fromiter(seqs, dtype=np.int64, count=len(cols))
        t_pub = np.fromiter(t_pubs, dtype=np.int64, count=len(cols))
        values = np.array(bodies, dtype=float).reshape(len(cols), len(self._values[ch]))  # validated floats
        if kept is not None:
            j, new, t_pub, values = j[kept], new[kept], t_pub[kept], values[kept]
        arrived = (seq[j] < self._k) & (self._k <= new)  # states of the step the barrier waits for
        if self._excused_columns:  # the lost are not waited for
            arrived &= ~self._excused[j]
        self._pending -= int(arrived.sum())
        seq[j] = new
        self._t_pub[ch][j] = t_pub
        self._taken[j] += 1
        for f, column in zip(self._values[ch], values.T, strict=True):
            self._values[ch][f][j] = column
        return restarted

    # -- the barrier ------------------------------------------------------------------------------------------
    def expect(self, k: int) -> None:
        """Before tick k goes out: the barrier now waits for every unexcused agent's states of step k."""
        self._flush()
        with self._lock:
            self._k = k
            self._recount()

    def excuse(self, agents: Iterable[str]) -> None:
        """The agents the barrier no longer waits for (the lost: all of them, each time); others are ignored."""
        self._flush()
        columns = {self.columns[a] for a in agents if a in self.columns}
        if columns == self._excused_columns:  # the barrier asks on each of its looks; the lost seldom change
            return
        excused = np.zeros(len(self.ids), dtype=bool)
        excused[list(columns)] = True
        with self._lock:
            self._excused, self._excused_columns = excused, columns
            self._recount()

    def _recount(self) -> None:
        self._pending = sum(int(((s < self._k) & ~self._excused).sum()) for s in self._seq.values())

    def complete(self) -> bool:
        """Every unexcused agent's states of the awaited step are in."""
        self._flush()
        with self._lock:
            return self._pending <= 0

    def late(self) -> list[str]:
        """The unexcused agents whose states of the awaited step are not all in."""
        self._flush()
        with self._lock:
            behind = self._behind(self._k) & ~self._excused
        return [a for a, late in zip(self.ids, behind, strict=True) if late]

    # -- readers ----------------------------------------------------------------------------------------------
    def behind(self, k: int) -> np.ndarray:
        """Per column: some channel's newest state is older than step k."""
        self._flush()
        with self._lock:
            return self._behind(k)

    def _behind(self, k: int) -> np.ndarray:
        return np.min(np.stack(list(self._seq.values())), axis=0) < k

    def published_lag(self, epoch_s: float, period_s: float) -> np.ndarray:
        """Real time, per column: how long after its step was due (``epoch_s + seq · period_s``) the newest state
        was published, s, by the sender's own stamp — so a link that is down makes no agent look late; 0 before
        its first state."""
        self._flush()
        with self._lock:
            lags = [np.where(seq >= 0, t_pub / 1e9 - (epoch_s + seq * period_s), 0.0)
                    for seq, t_pub in zip(self._seq.values(), self._t_pub.values(), strict=True)]
        return np.max(np.stack(lags), axis=0)

    def seq_range(self, columns: np.ndarray) -> tuple[int, int]:
        """The oldest and the newest step of these agents' newest states, over every channel."""
        self._flush()
        with self._lock:
            return (int(min(s[columns].min() for s in self._seq.values())),
                    int(max(s[columns].max() for s in self._seq.values())))

    def latest(self) -> Latest:
        """A copy of every agent's newest float fields."""
        self._flush()
        with self._lock:
            return {ch: {f: v.copy() for f, v in fields.items()} for ch, fields in self._values.items()}

    def board(self, coupled: Mapping[str, Sequence[str]]) -> dict[str, Any]:
        """The coupled fields of every agent as they stand, as a tick's state board (`board_entry` per channel)."""
        self._flush()
        with self._lock:
            return {ch: board_entry(self._seq[ch], self._t_pub[ch], {f: self._values[ch][f] for f in fields})
                    for ch, fields in coupled.items() if fields}

    def taken(self) -> dict[str, tuple[int, int]]:
        """Per agent heard from: (states applied, the step of its newest) — what the coordinator saw of it."""
        self._flush()
        with self._lock:
            newest = np.max(np.stack(list(self._seq.values())), axis=0)
            return {a: (int(self._taken[j]), int(newest[j])) for a, j in self.columns.items() if self._taken[j]}

    def dropped(self) -> dict[str, int]:
        """Rejected messages by reason."""
        self._flush()
        with self._lock:
            return self._drops.by_reason()
