"""The state board: lockstep inputs carried by the coordinator's tick instead of agent-to-agent messages.

On the *mesh* every state goes to every agent that listens to it: N(N−1) deliveries a step for an all-to-all
coupling, which costs more than HELICS or mosaik from N ≈ 16 on. On the *board* the coordinator — which receives
every state anyway, for the barrier and the utility — puts the step-(k−1) values of the coupled fields into tick k:
2N messages a step. Every agent is still its own process and still publishes its state (the recorder and the
coordinator hear it); it only stops subscribing to its neighbours. The values are the very float64 the agents
published, so lockstep stays bit-equal to the engine.

Each channel's entry packs its columns as little-endian bytes (one ``np.frombuffer`` instead of validating N
floats in Python, which matters at 10 000 agents): ``seq`` (int64, the step of each value: a lost agent's stale
value is masked out), ``t_pub`` (int64 ns, its publisher's stamp: link delay is then agent → coordinator → agent,
measured end to end) and ``values`` (field → float64).
"""

from __future__ import annotations

import threading
from collections.abc import Iterator, Mapping, Sequence
from typing import Any, Literal

import msgspec
import numpy as np

from gridswarm import messages
from gridswarm.config.scenario import Scenario
from gridswarm.errors import ConfigError, StepTimeoutError
from gridswarm.wire import MAX_PAYLOAD_BYTES, Drop, DropCounter, Rejected, narrowed_decoder

Exchange = Literal["mesh", "board"]
_WINDOW = 256  # steps of delays kept for the link percentiles (float32, listened columns only: 10 MB at 10 000)
_STATS_COLUMNS = 1024  # columns whose percentiles are taken at once (each column's alone: the same floats)
_KEEP = 4  # boards kept: lockstep asks for k−1 right after tick k brought it
_PENDING = 32  # boards whose link statistics are folded in at once


def exchange_of(scenario: Scenario, impaired: bool) -> Exchange:
    """How a run's agents get their neighbours' states; the coordinator and every agent call this alike.

    The board needs the lockstep barrier (in real time there is no tick to carry it) and a link layer that treats
    every receiver alike: emulated impairments give each receiving row its own fate per message, and a real network
    (``--net real``) impairs each agent's own link — both are properties of the mesh."""
    wanted = scenario.launch.exchange
    reasons = []
    if scenario.mode != "lockstep":
        reasons.append(f"mode is {scenario.mode}")
    if impaired:
        reasons.append("emulated link impairments act per receiving agent")
    if scenario.net.mode == "real":
        reasons.append("net.mode = 'real' impairs each agent's own links")
    if not reasons:
        return "mesh" if wanted == "mesh" else "board"
    if wanted == "board":
        raise ConfigError(scenario.source, [("launch.exchange", f"'board' needs lockstep without per-link "
                                                                f"impairments: {'; '.join(reasons)}")])
    return "mesh"


def tick_max_bytes(n_agents: int, coupled: Mapping[str, Sequence[str]]) -> int:
    """The largest tick an agent accepts: the wire's limit plus the board (seq, t_pub and each coupled field,
    8 bytes per agent each): 240 kB at 10 000 agents with one field. Only the authenticated coordinator's tick
    gets this; every other message keeps the wire's limit."""
    per_agent = sum(8 * (2 + len(fields)) for fields in coupled.values() if fields)
    return MAX_PAYLOAD_BYTES + n_agents * per_agent + 1024


def board_entry(seq: np.ndarray, t_pub: np.ndarray, values: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """One channel of a tick's board (the coordinator side)."""
    return {
        "seq": seq.astype("<i8").tobytes(),
        "t_pub": t_pub.astype("<i8").tobytes(),
        "values": {f: v.astype("<f8").tobytes() for f, v in values.items()},
    }


class BoardColumns(msgspec.Struct, forbid_unknown_fields=True):
    """One channel's entry of a tick's board exactly as `board_entry` writes it, decoded by `tick_decoder`."""

    seq: bytes
    t_pub: bytes
    values: dict[str, bytes]


def tick_decoder() -> msgspec.msgpack.Decoder:
    """The compiled decoder of the coordinator's tick with its board (every agent's every step): the tick's
    envelope straight into structs, no Python check per field. What it refuses goes to `gridswarm.wire.decode`."""
    return narrowed_decoder(messages.TICK.name, {"board": dict[str, BoardColumns]})


def _column(raw: Any, dtype: str, n: int, what: str) -> np.ndarray:
    if not isinstance(raw, bytes) or len(raw) != 8 * n:
        raise Rejected(Drop.BODY, f"board {what}: expected {8 * n} bytes")
    return np.frombuffer(raw, dtype=dtype)


def parse_entry(entry: Any, n: int, fields: Sequence[str]) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """One channel of a tick's board (a map, or `BoardColumns`) → (seq, t_pub, field → values), each (n,); raises
    `Rejected`."""
    if isinstance(entry, BoardColumns):
        raw_seq, raw_t_pub, raw_values = entry.seq, entry.t_pub, entry.values
    elif isinstance(entry, dict) and isinstance(entry.get("values"), dict):
        raw_seq, raw_t_pub, raw_values = entry.get("seq"), entry.get("t_pub"), entry["values"]
    else:
        raise Rejected(Drop.BODY, "board entry must be a map with values")
    values = {f: _column(raw_values.get(f), "<f8", n, f) for f in fields}
    for v in values.values():
        if not np.isfinite(v).all():
            raise Rejected(Drop.NON_FINITE, "board values")
    return _column(raw_seq, "<i8", n, "seq"), _column(raw_t_pub, "<i8", n, "t_pub"), values


class BoardInbox:
    """What the agents of one process take from the board of one channel; the same reading interface as
    `gridswarm.runtime.neighbours.NeighbourTable` in lockstep (``inputs_at``, ``forget``, ``link_report``)."""

    def __init__(self, ids: Sequence[str], listens: np.ndarray, fields: Sequence[str], channel: str,
                 drops: DropCounter, source: str) -> None:
        """``listens``: (n, N) bool rows of this process's agents; ``source``: who sends the board (counted as
        the source of a malformed one)."""
        self.ids = list(ids)
        self.listens = read_only(listens)
        self.fields = list(fields)
        self.channel = channel
        self.drops = drops
        self.source = source
        n_all = self.listens.shape[1]
        self._columns = self.listens.any(axis=0)
        self._heard = np.flatnonzero(self._columns)  # columns with link statistics
        self._live = np.ones(n_all, dtype=bool)
        self._all_live = True
        self._boards: dict[int, tuple[dict[str, np.ndarray], np.ndarray]] = {}  # step → (values, seq)
        self._cond = threading.Condition()
        self._newest = -1  # the newest board's step
        self._waiting = 0  # threads inside inputs_at waiting for a board: only then is a notify worth its cost
        # a board's link statistics are only written down as it comes: folded into the columns' counts `_PENDING`
        # boards at a time, or when a report asks (every agent pays a board's bookkeeping on every step; the
        # reports come every few seconds)
        self._pending: list[tuple[int, np.ndarray, np.ndarray, int]] = []  # (step, seq, t_pub, recv_ns) per board
        # link statistics, vectorized over columns: a board brings every neighbour's value at once
        self._received_total = 0
        self._received = np.zeros(n_all, dtype=np.int64)
        self._first = np.full(n_all, -1, dtype=np.int64)  # the step of each column's first fresh value, and last
        self._last = np.full(n_all, -1, dtype=np.int64)
        self._unseen: np.ndarray | None = self._columns.copy()  # listened columns with no fresh value yet, if any
        self._delays_ms = np.zeros((_WINDOW, self._heard.size), dtype=np.float32)
        self._delay_rows = 0
        self._names = np.array(self.ids, dtype=object)
        self._by_name = np.argsort(self._names)  # link reports list sources in order of agent id, as the mesh does
        self._stats: tuple[int, dict[str, np.ndarray]] | None = None

    @property
    def received(self) -> int:
        """Fresh values taken from the boards, over every listened column."""
        with self._cond:
            self._fold()
            return self._received_total

    def on_board(self, k: int, entry: Any, recv_ns: int) -> None:
        """Tick ``k``'s entry for this channel (values of step k−1). A malformed one is counted, not stored: the
        agent then times out on that step with a clear error rather than step on a guess."""
        try:
            seq, t_pub, values = parse_entry(entry, len(self.ids), self.fields)
        except Rejected as exc:
            with self._cond:
                self.drops.count(self.source, exc.reason, exc.detail)
            return
        with self._cond:
            if k - 1 <= self._newest:
                return  # a repeated tick (the coordinator re-sends one when an agent is lost or back), or older
            self._newest = k - 1
            self._boards[k - 1] = ({f: v[None, :] for f, v in values.items()}, seq)
            if len(self._boards) > _KEEP:
                del self._boards[min(self._boards)]
            self._pending.append((k - 1, seq, t_pub, recv_ns))  # views of the tick's bytes: nothing copied
            if len(self._pending) == _PENDING:
                self._fold()
            if self._waiting:  # on the board the step runs in this very callback: nobody waits, as a rule
                self._cond.notify_all()

    def _fold(self) -> None:
        """The pending boards into the columns' counts and the delay window, all at once (caller holds the lock).
        Boards come in step order, so a column's fresh values are steps first…last, and what it lost is the rest
        of that range (`_lost`)."""
        pending, self._pending = self._pending, []
        if not pending:
            return
        step, seq, t_pub, recv_ns = zip(*pending, strict=True)
        m, steps = len(pending), np.array(step)[:, None]
        fresh = (np.stack(seq) == steps) & self._columns  # (m, N)
        self._received_total += int(fresh.sum())
        self._received += fresh.sum(axis=0)
        self._last = np.maximum(self._last, np.where(fresh, steps, -1).max(axis=0))
        if self._unseen is not None:
            first = self._unseen & fresh.any(axis=0)
            self._first[first] = np.where(fresh[:, first], steps, np.iinfo(np.int64).max).min(axis=0)
            self._unseen &= ~first
            self._unseen = self._unseen if self._unseen.any() else None
        h = self._heard
        delays = (np.array(recv_ns)[:, None] - np.stack(t_pub)[:, h]) / 1e6
        delays[~fresh[:, h]] = np.nan
        self._delays_ms[(self._delay_rows + np.arange(m)) % _WINDOW] = delays
        self._delay_rows += m

    def _lost(self) -> np.ndarray:
        """Per column: steps between its first and last fresh value that brought none."""
        return np.where(self._received > 0, self._last - self._first + 1 - self._received, 0)

    def forget(self, agents: Sequence[str]) -> None:
        """Lost agents: no longer coupled (their seq on the board stops at their last step anyway)."""
        column = {a: j for j, a in enumerate(self.ids)}
        with self._cond:
            for a in agents:
                if a in column:
                    self._live[column[a]] = False
                    self._all_live = False

    def inputs_at(self, seq: int, timeout_s: float) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Every in-neighbour's value of step ``seq``, as tick ``seq + 1`` brought them."""
        with self._cond:
            if seq not in self._boards:
                self._waiting += 1
                try:
                    if not self._cond.wait_for(lambda: seq in self._boards, timeout_s):
                        raise StepTimeoutError(seq, [f"{self.source} (board)"], timeout_s)
                finally:
                    self._waiting -= 1
            # the values are read-only views of the tick's bytes, as the listens are: no model may write its inputs
            values, seqs = self._boards[seq]
            if self._all_live and (seqs == seq).all():  # every column fresh: the mask is the graph, no (n, N) copy
                return dict(values), self.listens
            usable = (seqs == seq) & self._live
            if usable[self._heard].all():
                return dict(values), self.listens
            return dict(values), self.listens & usable[None, :]

    def latest(self, stale_after_s: float | None = None) -> tuple[dict[str, np.ndarray], np.ndarray]:
        raise RuntimeError("the board exists only in lockstep")  # exchange_of never picks it in real time

    def link_reports(self, rows: Sequence[int] | None = None) -> Iterator[dict[str, list]]:
        """`link_report` of the process's rows ``rows`` (default: all), in that order, one at a time (each is
        O(N))."""
        return (self.link_report(row) for row in (range(self.listens.shape[0]) if rows is None else rows))

    def link_report(self, row: int = 0) -> dict[str, list]:
        """Incoming links of the process's ``row``-th agent, in the body of an ``agent.links`` message. On the board
        every row of a process hears a column alike, so the percentiles are taken once per report for all columns
        (a shard host of 2 500 rows at N = 10 000 would otherwise take 25 M of them)."""
        with self._cond:
            self._fold()
            stats = self._column_stats()
            cols = self._by_name[self.listens[row][self._by_name]]  # listened columns, in order of agent id
            return {
                "src": self._names[cols].tolist(),
                "received": self._received[cols].tolist(),
                "lost": self._lost()[cols].tolist(),
                "duplicated": [0] * cols.size,  # one board per step: a duplicated tick is ignored whole
                "reordered": [0] * cols.size,
                **{k: v[cols].tolist() for k, v in stats.items()},
            }

    def _column_stats(self) -> dict[str, np.ndarray]:
        """Delay p50 / p99 / max (ms) of every column over the window, cached until the next board; 0 where none."""
        if self._stats is not None and self._stats[0] == self._delay_rows:
            return self._stats[1]
        n_all = self.listens.shape[1]
        stats = {k: np.zeros(n_all) for k in ("delay_p50_ms", "delay_p99_ms", "delay_max_ms")}
        window = self._delays_ms[: min(self._delay_rows, _WINDOW)]
        for a in range(0, self._heard.size, _STATS_COLUMNS):  # a few columns at a time: the whole window in
            d = window[:, a : a + _STATS_COLUMNS].astype(float)  # float64, sorted, would be 60 MB at N = 10 000
            seen = np.isfinite(d).any(axis=0) if d.size else np.zeros(d.shape[1], dtype=bool)
            if seen.any():
                d = d[:, seen]
                p50, p99 = nan_percentiles(d, (50, 99))
                for k, v in zip(stats, (p50, p99, np.nanmax(d, axis=0)), strict=True):
                    stats[k][self._heard[a : a + _STATS_COLUMNS][seen]] = v
        self._stats = (self._delay_rows, stats)
        return stats


def read_only(listens: np.ndarray) -> np.ndarray:
    """The (n, N) listens rows of a process as a read-only view, no copy (a shard host's rows at N = 10 000 are
    20 MB): an inbox hands them out as the step's mask when every neighbour was heard, and no model may write it."""
    view = np.asarray(listens, dtype=bool).view()
    view.flags.writeable = False
    return view


def nan_percentiles(d: np.ndarray, qs: Sequence[float]) -> list[np.ndarray]:
    """``np.nanpercentile(d, q, axis=0)`` for each q (numpy's default 'linear' method, the same floats) of a 2-D
    array whose every column has a finite value — in a few whole-array operations, where numpy's own loops over
    the columns in Python (≈ 9 ms a link report at N = 64, in every agent at once)."""
    s = np.sort(d, axis=0)  # NaN sorts last
    n = np.isfinite(d).sum(axis=0)
    cols = np.arange(d.shape[1])
    out = []
    for q in qs:
        q = q / 100
        virtual = (n - 1) * q  # numpy's index for 'linear', computed as numpy does
        below = np.floor(virtual).astype(np.intp)
        gamma = virtual - below
        a, b = s[np.clip(below, 0, n - 1), cols], s[np.clip(below + 1, 0, n - 1), cols]
        diff = b - a
        out.append(np.where(gamma >= 0.5, b - diff * (1 - gamma), a + diff * gamma))  # numpy's _lerp
    return out
