"""The neighbour table: what the agents of one process know of their in-neighbours on one channel.

Filled from Zenoh callbacks. Per neighbour it keeps the values of its last few seqs — none more than ``history``
behind the newest stored (lockstep asks for exactly step k−1, which a fast neighbour may already have overtaken
with step k) — the newest value and when it came, and link statistics per (receiving agent, source). Every
sample passes `gridswarm.wire.decode` (a neighbour's state as senders write it: the same compiled decoder, read
straight into its struct) and the sender's seq window (`gridswarm.security.seqwindow`); a bad one is counted per
source and reason and never raised. With
emulated impairments (`gridswarm.impair`) each receiving row gets its own fate per message and its own choice of
value (see that module for the rules).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from itertools import compress
from operator import attrgetter
from typing import TYPE_CHECKING, Any

import numpy as np

from gridswarm.batch import BATCH_SUFFIX, unbatch
from gridswarm.errors import StepTimeoutError
from gridswarm.impair import Impairment
from gridswarm.names import COORDINATOR, split_key
from gridswarm.runtime.links import LinkStats, percentiles, report
from gridswarm.security.auth import Credentials, authentic, mac_of
from gridswarm.security.seqwindow import Seq, SeqWindow
from gridswarm.state_board import parse_entry, read_only
from gridswarm.wire import MAX_PAYLOAD_BYTES, REFUSED, Drop, DropCounter, Rejected, typed_decoder

if TYPE_CHECKING:
    import zenoh

Values = tuple[float, ...]
Received = tuple[str, bytes, bytes | None, int]  # key expression, payload, MAC (signed runs), arrival ns
Decoded = tuple[str, int, float, int, Values, int]  # a plain state: source, seq, t_sim, t_pub, its fields, arrival ns
_TAKE = Seq.TAKE


class NeighbourTable:
    """``on_sample`` runs on Zenoh's threads (``on_samples`` in the agent loop, draining a queue); the agent
    loop reads under the same lock."""

    def __init__(
        self,
        ids: Sequence[str],
        listens: np.ndarray | Sequence[int],
        fields: Sequence[str],
        expected_type: str,
        channel: str,
        history: int = 4,
        max_bytes: int = MAX_PAYLOAD_BYTES,
        drops: DropCounter | None = None,
        batches: Mapping[str, Sequence[str]] | None = None,
        impair: Impairment | None = None,
        rows: Sequence[int] | None = None,
        credentials: Credentials | None = None,
    ) -> None:
        """``listens``: (n, N) bool rows of this process's agents (or, for one agent, its neighbour indices);
        ``rows``: those agents' indices in the population (needed with ``impair``); ``batches``: first agent of
        each shard → its agents, when shards send batches (see gridswarm.batch)."""
        self.ids = list(ids)
        self.column = {a: j for j, a in enumerate(self.ids)}
        n_all = len(self.ids)
        if not isinstance(listens, np.ndarray):
            row = np.zeros((1, n_all), dtype=bool)
            row[0, list(listens)] = True
            listens = row
        self.listens = read_only(listens)
        self.rows = list(rows) if rows is not None else list(range(self.listens.shape[0]))
        self.neighbours = [int(j) for j in np.flatnonzero(self.listens.any(axis=0))]
        self._neighbour_column = {self.ids[j]: j for j in self.neighbours}  # listened-to agent → its column
        self.fields = list(fields)
        self._field = self.fields[0] if len(self.fields) == 1 else None  # the common one-field channel, unlooped
        self._get = attrgetter(*self.fields)  # the values off a compiled body struct
        self.expected_type = expected_type
        self.batch_type = expected_type + BATCH_SUFFIX
        self.channel = channel
        self.impair = impair if impair is not None and impair.active else None
        self.history = max(history, self.impair.history_steps() + 2) if self.impair else history
        self.max_bytes = max_bytes
        self.drops = drops if drops is not None else DropCounter()
        self.batches = dict(batches or {})
        self.credentials = credentials
        self.window = SeqWindow(signed=credentials is not None)
        # the fast path decodes straight into the expected type's struct; a signed run checks the MAC first
        self._typed = typed_decoder(expected_type) if credentials is None else None
        self.received = 0
        # unimpaired, every agent of this process hears a sender's message at the same moment, so its link from
        # that sender has the same statistics for all of them: one object per sender, shared — a shard host of n
        # agents observes a message once, not n times, and holds O(N) of them, not one per (row, sender) (20 M at
        # 2 000 rows × 10 000). Impaired, each link has its own fate, and its own object.
        self._shared: dict[int, LinkStats] = {}  # unimpaired: sender → the statistics all rows share
        self._listeners: dict[int, list[int]] = {}  # impaired: sender → the rows that listen to it
        self.links: dict[tuple[int, int], LinkStats] = {}  # impaired: (row, sender) → its own statistics
        if self.impair is None:
            self._shared = {j: LinkStats() for j in self.neighbours}
            self._links_of = {j: [stats] for j, stats in self._shared.items()}
        else:
            self._listeners = {j: [int(r) for r in np.flatnonzero(self.listens[:, j])] for j in self.neighbours}
            self.links = {(r, j): LinkStats() for j, rs in self._listeners.items() for r in rs}
            self._links_of = {j: [self.links[(r, j)] for r in rs] for j, rs in self._listeners.items()}
        self._by_seq: dict[int, dict[int, Values]] = {j: {} for j in self.neighbours}
        self._latest: dict[int, tuple[int, Values]] = {}
        self._heard_ns: dict[int, int] = {}
        # impaired: per (row, column) the usable messages seq → (usable at step, visible at ns, values)
        self._usable: dict[tuple[int, int], dict[int, tuple[int, int, Values]]] = {p: {} for p in self.links}
        self._chosen: dict[tuple[int, int], tuple[int, Values]] = {}
        self._forgotten: set[int] = set()
        self._sources: dict[str, str] = {}  # key expression → source agent
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._waiting = 0  # agent-loop threads inside inputs_at: only then is a notify worth its cost
        self._u = {f: np.zeros((1, n_all)) for f in self.fields}
        self._heard = np.zeros(n_all, dtype=bool)

    # -- the callback side -------------------------------------------------------------------------------
    def on_zenoh(self, sample: zenoh.Sample) -> None:
        """The subscriber callback: a Zenoh sample of this channel (its attachment is the MAC on a signed run)."""
        self.on_sample(str(sample.key_expr), sample.payload.to_bytes(),
                       mac_of(sample) if self.credentials is not None else None)

    def on_sample(self, key_expr: str, payload: bytes, mac: bytes | None = None, recv_ns: int | None = None) -> None:
        """One sample of this channel (a callback's); ``recv_ns``: when it arrived, if not now. `on_samples` is
        this for a whole drain; the two are kept apart because a callback's one sample cannot afford the loop's
        set-up (+0.4 µs, a fifth of this path), and a test feeds both the same stream."""
        if recv_ns is None:
            recv_ns = time.time_ns()
        source = self._sources.get(key_expr)
        if source is None:
            source = self._source_of(key_expr)
        typed = self._typed
        if typed is not None and len(payload) <= self.max_bytes:
            # nearly every message: a neighbour's state, exactly as senders write it, read straight off the
            # compiled struct; anything else — or anything it refuses — takes the full path, which names the reason
            try:
                env = typed.decode(payload)
            except REFUSED:
                env = None
            if env is not None and env.src == source and source in self.column:
                body, seq = env.body, env.seq
                values = (float(self._get(body)),) if self._field else tuple(map(float, self._get(body)))
                j = self._neighbour_column.get(source)
                with self._lock:
                    if j is None or not self.window.take_next(source, seq):
                        # an agent heard but not listened to, or a seq the window must judge (replay, jump, restart)
                        self._admit(source, seq, env.t_sim, env.t_pub, ((source, values),), recv_ns)
                        return
                    self._store(j, seq, env.t_sim, env.t_pub, values, recv_ns)
                    if self._waiting:
                        self._cond.notify_all()
                return
        self._on_sample_checked(source, key_expr, payload, mac, recv_ns)

    def on_samples(self, samples: Iterable[Received]) -> None:
        """Samples of this channel in arrival order, all a queue held (`Intake.drain`): `on_sample`'s work, with
        the fast-decoded ones of each run stored under one lock acquisition. What the fast decoder refuses takes
        the full path in its place in the order, since a seq window judges a sender's seqs in the order they
        came."""
        typed, sources, column, get, one = self._typed, self._sources, self.column, self._get, self._field
        max_bytes = self.max_bytes
        decoded: list[Decoded] = []
        for key_expr, payload, mac, recv_ns in samples:
            source = sources.get(key_expr)
            if source is None:
                source = self._source_of(key_expr)
            try:
                env = typed.decode(payload) if typed is not None and len(payload) <= max_bytes else None
            except REFUSED:
                env = None
            if env is None or env.src != source or source not in column:
                self._take(decoded)
                decoded = []
                self._on_sample_checked(source, key_expr, payload, mac, recv_ns)
                continue
            body = env.body
            values = (float(get(body)),) if one else tuple(map(float, get(body)))
            decoded.append((source, env.seq, env.t_sim, env.t_pub, values, recv_ns))
        self._take(decoded)

    def _take(self, decoded: Sequence[Decoded]) -> None:
        """Fast-decoded states into the table, under one lock: the next seq of a listened-to sender is stored
        as it is; an agent heard but not listened to, or a seq the window must judge (replay, jump, restart),
        goes through `_admit`."""
        if not decoded:
            return
        neighbour, take_next, store = self._neighbour_column.get, self.window.take_next, self._store
        with self._lock:
            for source, seq, t_sim, t_pub, values, recv_ns in decoded:
                j = neighbour(source)
                if j is None or not take_next(source, seq):
                    self._admit(source, seq, t_sim, t_pub, ((source, values),), recv_ns)
                    continue
                store(j, seq, t_sim, t_pub, values, recv_ns)
            if self._waiting:
                self._cond.notify_all()

    def _on_sample_checked(self, source: str, key_expr: str, payload: bytes, mac: bytes | None, recv_ns: int) -> None:
        # decoding is pure: done outside the lock, so the agent loop is never held up by it
        try:
            if source not in self.column:
                raise Rejected(Drop.UNKNOWN_SOURCE, key_expr)
            env = authentic(payload, mac, source, self.credentials, self.max_bytes)
            if env.type == self.expected_type:
                body = env.body
                entries = ((source, tuple([float(body[f]) for f in self.fields])),)
            elif env.type == self.batch_type and source in self.batches:
                entries = unbatch(env.body, self.fields, self.batches[source])
            else:
                raise Rejected(Drop.UNKNOWN_TYPE, f"{env.type} on a {self.expected_type} channel")
        except Rejected as exc:
            with self._lock:
                self.drops.count(source, exc.reason, exc.detail)
            return
        self._admit(source, env.seq, env.t_sim, env.t_pub, entries, recv_ns)

    def _admit(self, source: str, seq: int, t_sim: float, t_pub: int, entries: Iterable[tuple[str, Values]],
               recv_ns: int) -> None:
        """A valid message of ``source`` (one agent's values, or its shard's batch): through the seq window into
        the table."""
        with self._lock:  # the bare lock (C), not the condition's Python-level context manager
            verdict = self.window.admit(source, seq)
            if verdict is not _TAKE:
                if isinstance(verdict, Drop):
                    self.drops.count(source, verdict, f"seq {seq}, newest {self.window.newest(source)}")
                    return
                self._forget_values([agent for agent, _ in entries])
            for agent, vals in entries:
                if agent in self._neighbour_column:  # others are legitimate, just not listened to
                    self._store(self.column[agent], seq, t_sim, t_pub, vals, recv_ns)
            if self._waiting:
                self._cond.notify_all()

    def _source_of(self, key_expr: str) -> str:
        """The sending agent a key expression names (remembered, up to a bound: a flood of odd keys cannot grow
        the table)."""
        parts = split_key(key_expr)
        source = parts[1] if parts else key_expr
        if len(self._sources) < 4 * len(self.ids) + 64:
            self._sources[key_expr] = source
        return source

    def _forget_values(self, agents: Iterable[str]) -> None:
        """What these senders said before their stream moved (`Seq.RESTART`): none of it is newer any more."""
        for j in (self.column[a] for a in agents if a in self._neighbour_column):
            self._by_seq[j].clear()
            self._latest.pop(j, None)
            for r in self._listeners.get(j, ()):  # impaired only
                if (r, j) in self._usable:
                    self._usable[(r, j)] = {}
                self._chosen.pop((r, j), None)

    def _store(self, j: int, seq: int, t_sim: float, t_pub: int, values: Values, recv_ns: int) -> None:
        past = self._by_seq[j]
        if seq in past:
            for link in self._links_of[j]:
                link.duplicated += 1
            self.drops.count(self.ids[j], Drop.DUPLICATE, f"seq {seq}")
            return
        past[seq] = values
        past.pop(seq - self.history, None)  # in order, the one to go: a dict pop, not a min() over the keys
        if len(past) > self.history:
            del past[min(past)]
        latest = self._latest.get(j)
        if latest is None or latest[0] < seq:
            self._latest[j] = (seq, values)
            self._heard_ns[j] = recv_ns
        self.received += 1
        transport_ms = (recv_ns - t_pub) / 1e6
        shared = self._shared.get(j)
        if shared is not None:  # unimpaired
            shared.observe(seq, transport_ms)
            return
        self._store_impaired(j, seq, t_sim, values, recv_ns, transport_ms)

    def _store_impaired(
        self, j: int, seq: int, t_sim: float, values: Values, recv_ns: int, transport_ms: float
    ) -> None:
        listeners = self._listeners[j]
        dst = np.array([self.rows[r] for r in listeners])
        fate = self.impair.fate(self.channel, dst, np.full(dst.shape, j), seq, t_sim)
        steps = self.impair.delay_steps(fate.delay_s)
        for i, r in enumerate(listeners):
            if fate.lost[i]:
                continue  # the seq gap in this link's statistics records it
            vals = values
            field = self.impair.corrupted_field(self.channel, int(dst[i]), j)
            if field is not None and fate.bias[i] != 0 and field in self.fields:
                f = self.fields.index(field)
                vals = (*values[:f], values[f] + float(fate.bias[i]), *values[f + 1 :])
            usable = self._usable[(r, j)]
            usable[seq] = (seq + int(steps[i]), recv_ns + int(fate.delay_s[i] * 1e9), vals)
            if len(usable) > self.history:
                del usable[min(usable)]
            self.links[(r, j)].observe(seq, transport_ms + 1e3 * float(fate.delay_s[i]))
            if fate.duplicated[i]:
                self.links[(r, j)].duplicated += 1

    # -- the agent-loop side -----------------------------------------------------------------------------
    def _fill(self, chosen: Mapping[int, Values]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """field → (1, N) values and the (n, N) mask, when every row sees the same values."""
        self._heard[:] = False
        for j, values in chosen.items():
            self._heard[j] = True
            for f, v in zip(self.fields, values, strict=True):
                self._u[f][0, j] = v
        u = {f: a.copy() for f, a in self._u.items()}
        if len(chosen) == len(self.neighbours) and not self._forgotten:
            return u, self.listens  # every neighbour heard: the mask is the graph (read-only), no (n, N) copy
        return u, self.listens & self._heard[None, :]

    def _fill_rows(self, usable_now) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """field → (n, N) values and the (n, N) mask, each row choosing per link (impaired)."""
        n, n_all = self.listens.shape
        u = {f: np.zeros((n, n_all)) for f in self.fields}
        mask = np.zeros((n, n_all), dtype=bool)
        for (r, j), usable in self._usable.items():
            best = self._chosen.get((r, j), (-1, ()))
            for s, entry in usable.items():
                if s > best[0] and usable_now(s, entry):
                    best = (s, entry[2])
            if best[0] >= 0:
                self._chosen[(r, j)] = best
                mask[r, j] = True
                for f, v in zip(self.fields, best[1], strict=True):
                    u[f][r, j] = v
        return u, mask

    def fill_from_board(self, k: int, entry: Any, dt: float) -> None:
        """A repeated tick k with a board (the coordinator re-sends one when an agent is lost or restarts): the
        step-(k−1) values it holds, for neighbours whose own message of k−1 never came here — the sender died with
        it in flight to some receivers only. The same floats it sent, so lockstep stays exact. Not with emulated
        impairments: there each receiver's fate of that message is part of the run."""
        if self.impair is not None:
            return
        try:
            seq, t_pub, values = parse_entry(entry, len(self.ids), self.fields)
        except Rejected as exc:
            with self._cond:
                self.drops.count(COORDINATOR, exc.reason, exc.detail)
            return
        recv_ns = time.time_ns()
        with self._cond:
            for j in self.neighbours:
                if seq[j] == k - 1 and k - 1 not in self._by_seq[j]:
                    own = tuple(float(values[f][j]) for f in self.fields)
                    self._store(j, k - 1, (k - 1) * dt, int(t_pub[j]), own, recv_ns)
            self._cond.notify_all()

    def forget(self, agents: Sequence[str]) -> None:
        """Lost agents: no longer waited for, no longer coupled."""
        with self._cond:
            gone = {self.column[a] for a in agents if a in self.column} & set(self.neighbours)
            if gone:
                self._forgotten |= gone
                self.neighbours = [j for j in self.neighbours if j not in gone]
                for j in gone:
                    self._latest.pop(j, None)
                self._usable = {p: u for p, u in self._usable.items() if p[1] not in gone}
                self._cond.notify_all()  # a loop waiting for a lost neighbour's value goes on without it

    def joined_at(self, seq: int) -> None:
        """This process joins a run already at step ``seq`` (a resumed one): its senders' windows start there."""
        with self._cond:
            self.window.anchor(self.ids, seq)

    def inputs_at(self, seq: int, timeout_s: float) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Lockstep: every in-neighbour's value of exactly ``seq`` (waiting up to ``timeout_s`` for it to
        arrive); impaired, per link the newest value usable by step ``seq``, else the one used before."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                missing = [j for j in self.neighbours if seq not in self._by_seq[j]]
                if not missing:
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    raise StepTimeoutError(seq, [self.ids[j] for j in missing], timeout_s)
                self._waiting += 1
                try:
                    self._cond.wait(left)
                finally:
                    self._waiting -= 1
            if self.impair is None:
                return self._fill({j: self._by_seq[j][seq] for j in self.neighbours})
            oldest = seq - self.impair.history_steps()
            return self._fill_rows(lambda s, e: oldest <= s <= seq and e[0] <= seq)

    def latest(self, stale_after_s: float | None = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Real time: the newest value heard (impaired: visible by now) from each in-neighbour; unheard ones —
        and, with ``stale_after_s``, ones older than that — are masked out."""
        with self._cond:
            now = time.time_ns()
            if self.impair is None:
                oldest = now - int(stale_after_s * 1e9) if stale_after_s else 0
                return self._fill({j: v for j, (_, v) in self._latest.items() if self._heard_ns[j] >= oldest})
            return self._fill_rows(lambda s, e: e[1] <= now)

    def ages_s(self) -> dict[str, tuple[int, float]]:
        """Per heard neighbour: (seq of its newest value, seconds since that value arrived)."""
        now = time.time_ns()
        with self._cond:
            return {self.ids[j]: (seq, (now - self._heard_ns[j]) / 1e9) for j, (seq, _) in self._latest.items()}

    def link_reports(self, rows: Sequence[int] | None = None) -> Iterator[dict[str, list]]:
        """Incoming links of the process's agents ``rows`` (default: all), in that order, from one snapshot.
        Unimpaired, the rows share each sender's statistics, so the columns are read once for all of them and each
        row takes its own senders from them (a shard host of 250 agents at N = 1 000: 30 ms, not 300)."""
        rows = range(self.listens.shape[0]) if rows is None else rows
        if self.impair is not None:
            yield from (self.link_report(row) for row in rows)
            return
        with self._lock:
            order = sorted(self._shared, key=lambda j: self.ids[j])  # reports list senders by agent id
            stats = [self._shared[j] for j in order]
            pct = percentiles(stats)
            columns = {
                "src": [self.ids[j] for j in order], "received": [s.received for s in stats],
                "lost": [s.lost for s in stats], "duplicated": [s.duplicated for s in stats],
                "reordered": [s.reordered for s in stats], "delay_p50_ms": [p[0] for p in pct],
                "delay_p99_ms": [p[1] for p in pct], "delay_max_ms": [p[2] for p in pct],
            }
        for row in rows:  # one at a time: 2 000 rows' reports at N = 10 000 held at once would be gigabytes
            listened = self.listens[row, order].tolist() if order else []
            yield {k: list(compress(v, listened)) for k, v in columns.items()}

    def link_report(self, row: int = 0) -> dict[str, list]:
        """Incoming links of the process's ``row``-th agent."""
        with self._cond:
            sources = np.flatnonzero(self.listens[row]).tolist()
            links = self._shared if self.impair is None else {j: self.links[(row, j)] for j in sources}
            return report({self.ids[j]: links[j] for j in sources})
