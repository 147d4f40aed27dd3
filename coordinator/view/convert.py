"""Messages → Rerun-ready columns: the one conversion the live viewer and every replay share (docs/architecture.md §2).

Rerun cannot decode msgpack, so this module turns envelopes into plain numpy columns; `rerun_sink` (the only
module that calls ``rr.``) sends them. Input is a batch of decoded envelopes heard on one key, with their wall
(receive) times; nothing here knows whether they came from Zenoh or from an MCAP file.

What becomes what (entity paths grow from `gridswarm.names.entity_path`):
  * every numeric body field of a family message → a scalar series ``/<family>/<id>/<channel>/<field>``;
    a shard batch body (``ids`` + arrays) fans out to one series per id;
  * angle fields (``phase``, ``theta``, ``delta``) → a phase circle ``/swarm/<family>/<field>/circle``
    and the order parameter R = |(1/N) Σ_j e^{iθ_j}| (thesis Figs. 4.5, 4.9) at ``…/order_parameter``;
  * sum fields (``P``, ``s``) → the aggregate over agents, e.g. P_agg = Σ_j P η s_j (thesis §3.4), at
    ``/swarm/<family>/<field>/sum``;
  * ``coord`` references (tick/ref/event ``refs``) → ``/coord/refs/<name>``; events → a text log;
  * ``agent.links`` → per agent ``…/links/{delay_p50_ms,delay_p99_ms,loss}`` and the link table (graph, panel);
  * ``agent.status`` → per agent ``…/status/dropped/<reason>`` and ``/network/drops/<reason>`` over all agents.

Both timelines come with every row: ``sim_time`` (``t_sim``, s) and ``wall_time`` (receive time, ns).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from gridswarm import messages
from gridswarm.circular import order_parameter
from gridswarm.coordinator.view.snapshot import Snapshot
from gridswarm.names import COORDINATOR, entity_path, family_of, split_key

ANGLE_FIELDS = ("phase", "theta", "delta")
SUM_FIELDS = ("P", "s")
COORD = "coord"
NAN = math.nan


def field_path(agent: str, channel: str, name: str) -> str:
    return f"{entity_path(agent, channel)}/{name}"


def swarm_path(family: str, name: str, what: str) -> str:
    """A population-level entity of one family (outside the per-agent tree, so it never looks like an agent)."""
    return f"/swarm/{family}/{name}/{what}"


REFS = "/coord/refs"
EVENTS = "/coord/events"
NETWORK = "/network"


@dataclass
class ScalarColumns:
    """Rows sharing one time column: entity path → values, each as long as ``t_sim``."""

    t_sim: np.ndarray  # s of simulated time
    wall_ns: np.ndarray  # receive time, ns since the Unix epoch
    values: dict[str, np.ndarray]


@dataclass
class Frames:
    """Snapshots of one angle field over the population: ``positions`` (F, N, 2) on the unit circle."""

    path: str
    t_sim: np.ndarray
    wall_ns: np.ndarray
    positions: np.ndarray
    ids: list[str]


@dataclass
class Note:
    path: str
    t_sim: float
    wall_ns: int
    text: str
    markdown: bool = False


class Link(NamedTuple):
    """One measured link ``src → dst`` from the receiver's latest ``agent.links`` report."""

    received: int
    lost: int
    delay_p50_ms: float
    delay_p99_ms: float

    @property
    def loss(self) -> float:
        total = self.received + self.lost
        return self.lost / total if total else 0.0


@dataclass
class Graph:
    t_sim: float
    wall_ns: int
    nodes: list[str]
    links: dict[tuple[str, str], Link]


@dataclass
class Batch:
    """Everything converted since the last `Converter.take`."""

    scalars: list[ScalarColumns] = field(default_factory=list)
    frames: list[Frames] = field(default_factory=list)
    notes: list[Note] = field(default_factory=list)
    graph: Graph | None = None

    def n_scalars(self) -> int:
        return sum(len(c.t_sim) * len(c.values) for c in self.scalars)


class _Pending:
    """Rows of one time column being gathered, as array parts joined at `take`; every column stays aligned with
    the times (a field missing from some messages reads NaN there)."""

    __slots__ = ("n", "t", "values", "wall")

    def __init__(self) -> None:
        self.n = 0
        self.t: list[np.ndarray] = []
        self.wall: list[np.ndarray] = []
        self.values: dict[str, list[np.ndarray]] = {}

    def append(self, t: np.ndarray, wall: np.ndarray, cols: Mapping[str, np.ndarray]) -> None:
        for path, parts in self.values.items():
            if path not in cols:
                parts.append(np.full(len(t), NAN))
        for path, v in cols.items():
            parts = self.values.get(path)
            if parts is None:
                parts = self.values[path] = [np.full(self.n, NAN)] if self.n else []
            parts.append(v)
        self.t.append(t)
        self.wall.append(wall)
        self.n += len(t)

    def columns(self) -> ScalarColumns:
        vals = {p: np.concatenate(v).astype(np.float64, copy=False) for p, v in self.values.items()}
        return ScalarColumns(np.concatenate(self.t).astype(np.float64, copy=False),
                             np.concatenate(self.wall).astype(np.int64, copy=False), vals)


class Converter:
    """Accumulates converted messages; `take` hands them over as one `Batch` and starts afresh.

    ``max_cells`` bounds the phase-circle points per take (frames are thinned beyond it).
    """

    def __init__(self, max_cells: int = 2_000_000) -> None:
        self.max_cells = max_cells
        self._topics: dict[str, _Pending] = {}
        self._snaps: dict[tuple[str, str, str], Snapshot] = {}  # (family, field, "angle" | "sum")
        self._notes: list[Note] = []
        self.links: dict[tuple[str, str], Link] = {}
        self.nodes: dict[str, None] = {}  # agents in order of appearance
        self.drops: dict[str, dict[str, int]] = {}  # agent → reason → count
        self._net_changed: tuple[float, int] | None = None
        self.converted = 0
        self.skipped = 0

    # -- input --------------------------------------------------------------------------------------------------
    def add(self, topic: str, msgs: Sequence[Mapping[str, Any]], wall_ns: Sequence[int]) -> None:
        """Messages heard on ``topic`` (decoded envelope maps), with their receive times (ns)."""
        parts = _split(topic)
        if parts is None or not msgs:
            self.skipped += len(msgs)
            return
        agent, channel = parts
        kind = msgs[0]["type"]
        if kind in (messages.CHECKPOINT.name, messages.RECORDER_STATUS.name):
            self.skipped += len(msgs)  # a restart's state dump and the recorder's own failure: not series
            return
        self.converted += len(msgs)
        if family_of(agent) == COORD:
            for m, w in zip(msgs, wall_ns, strict=True):
                self._coord(m, w)
        elif kind == messages.LINKS.name:
            for m, w in zip(msgs, wall_ns, strict=True):
                self._links(agent, m, w)
        elif kind == messages.AGENT_STATUS.name:
            for m, w in zip(msgs, wall_ns, strict=True):
                self._status(agent, m, w)
        elif "ids" in msgs[0]["body"]:
            for m, w in zip(msgs, wall_ns, strict=True):
                self._shard(agent, channel, m, w)
        else:
            self._state(topic, agent, channel, msgs, list(wall_ns))

    def _state(self, topic: str, agent: str, channel: str, msgs: Sequence[Mapping[str, Any]], wall: list[int]) -> None:
        """Decoded envelopes → columns: one list comprehension per field (fields of the first and last message)."""
        first, last = msgs[0]["body"], msgs[-1]["body"]
        names = [k for k in {**first, **last} if _numeric(first.get(k, last.get(k)))]
        fields = {}
        for name in names:
            try:
                fields[name] = np.array([m["body"][name] for m in msgs], dtype=np.float64)
            except KeyError:  # an optional field some messages leave out
                fields[name] = np.array([m["body"].get(name, NAN) for m in msgs], dtype=np.float64)
        t = np.array([m["t_sim"] for m in msgs], dtype=np.float64)
        self.add_columns(topic, t, fields, np.asarray(wall, dtype=np.int64), counted=True)

    def add_columns(self, topic: str, t_sim: np.ndarray, fields: Mapping[str, np.ndarray], wall_ns: np.ndarray,
                    counted: bool = False) -> None:
        """State messages of one key already as columns (body field → values), e.g. from `replay_decode`."""
        parts = _split(topic)
        if parts is None:
            self.skipped += len(t_sim)
            return
        if not counted:
            self.converted += len(t_sim)
        agent, channel = parts
        pending = self._topics.get(topic)
        if pending is None:
            pending = self._topics[topic] = _Pending()
        pending.append(t_sim, wall_ns, {field_path(agent, channel, n): v for n, v in fields.items()})
        family = family_of(agent)
        self.nodes.setdefault(agent)
        for name, values in fields.items():
            self._snapshot(family, name, agent, t_sim, wall_ns, values)

    def _shard(self, shard: str, channel: str, m: Mapping[str, Any], wall: int) -> None:
        body = m["body"]
        for i, agent in enumerate(body["ids"]):
            one = {k: v[i] for k, v in body.items() if k != "ids" and isinstance(v, list) and len(v) > i}
            key = f"gs/_/{agent}/{channel}"
            self._state(key, agent, channel, [{"type": m["type"], "t_sim": m["t_sim"], "body": one}], [wall])

    def _snapshot(self, family: str, name: str, agent: str, t: np.ndarray, wall: np.ndarray, v: np.ndarray) -> None:
        kind = "angle" if name in ANGLE_FIELDS else "sum" if name in SUM_FIELDS else None
        if kind is not None:
            snap = self._snaps.get((family, name, kind))
            if snap is None:
                snap = self._snaps[(family, name, kind)] = Snapshot()
            snap.push(agent, t, wall, v)

    def _scalar(self, path: str, t_sim: float, wall: int, value: float) -> None:
        pending = self._topics.get(path)
        if pending is None:
            pending = self._topics[path] = _Pending()
        pending.append(np.array([t_sim], np.float64), np.array([wall], np.int64), {path: np.array([float(value)])})

    def _coord(self, m: Mapping[str, Any], wall: int) -> None:
        body, t = m["body"], m["t_sim"]
        for name, value in body.get("refs", {}).items():
            self._scalar(f"{REFS}/{name}", t, wall, value)
        if m["type"] == messages.EVENT.name:
            self._notes.append(Note(EVENTS, t, wall, f"{body['name']}: {body['refs']}"))
        elif m["type"] in (messages.RUN.name, messages.STATUS.name):
            shown = {k: v for k, v in body.items() if k not in ("published_by_key", "agents")}
            self._notes.append(Note(EVENTS, t, wall, f"{m['type']}: {shown}"))

    def _links(self, agent: str, m: Mapping[str, Any], wall: int) -> None:
        body, t = m["body"], m["t_sim"]
        self.nodes.setdefault(agent)
        srcs, received, lost = body["src"], body["received"], body["lost"]
        for src, *link in zip(srcs, received, lost, body["delay_p50_ms"], body["delay_p99_ms"], strict=True):
            self.links[(src, agent)] = Link(*link)
            self.nodes.setdefault(src)
        if srcs:
            heard, missed = sum(received), sum(lost)
            self._scalar(field_path(agent, "links", "delay_p50_ms"), t, wall, float(np.median(body["delay_p50_ms"])))
            self._scalar(field_path(agent, "links", "delay_p99_ms"), t, wall, max(body["delay_p99_ms"]))
            loss = missed / (heard + missed) if heard + missed else 0.0
            self._scalar(field_path(agent, "links", "loss"), t, wall, loss)
        self._net_changed = (t, wall)

    def _status(self, agent: str, m: Mapping[str, Any], wall: int) -> None:
        dropped = {k: int(v) for k, v in m["body"].get("dropped", {}).items()}
        self.drops[agent] = dropped
        for reason, count in dropped.items():
            self._scalar(field_path(agent, "status", f"dropped/{reason}"), m["t_sim"], wall, count)
        totals: defaultdict[str, int] = defaultdict(int)
        for counts in self.drops.values():
            for reason, count in counts.items():
                totals[reason] += count
        for reason, count in totals.items():
            self._scalar(f"{NETWORK}/drops/{reason}", m["t_sim"], wall, count)
        self._net_changed = (m["t_sim"], wall)

    # -- output -------------------------------------------------------------------------------------------------
    def take(self, final: bool = False) -> Batch:
        """Everything converted so far; population frames only for complete times unless ``final``."""
        batch = Batch(scalars=[p.columns() for p in self._topics.values() if p.n], notes=self._notes)
        self._topics, self._notes = {}, []
        for (family, name, kind), snap in self._snaps.items():
            times, wall, grid = snap.frames(self.max_cells, final)
            if not len(times):
                continue
            if kind == "angle":
                r = order_parameter(grid)
                batch.scalars.append(ScalarColumns(times, wall, {swarm_path(family, name, "order_parameter"): r}))
                positions = np.stack([np.cos(grid), np.sin(grid)], axis=-1)
                batch.frames.append(Frames(swarm_path(family, name, "circle"), times, wall, positions, list(snap.ids)))
            else:
                total = np.nansum(grid, axis=1)
                batch.scalars.append(ScalarColumns(times, wall, {swarm_path(family, name, "sum"): total}))
        if self._net_changed is not None:
            t, wall = self._net_changed
            batch.graph = Graph(t, wall, list(self.nodes), dict(self.links))
            batch.notes.append(Note(f"{NETWORK}/panel", t, wall, network_markdown(self.links, self.drops), True))
            self._net_changed = None
        return batch


def _split(topic: str) -> tuple[str, str] | None:
    """(agent, channel) of an agent key, or ("coord/0", channel) of a coordinator key ``gs/<run>/coord/<ch>``."""
    parts = split_key(topic)
    if parts is not None:
        return parts[1], parts[2]
    bits = topic.split("/")
    return (COORDINATOR, bits[3]) if len(bits) == 4 and bits[2] == COORD else None


def _numeric(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def network_markdown(links: Mapping[tuple[str, str], Link], drops: Mapping[str, Mapping[str, int]],
                     worst: int = 25) -> str:
    """The network panel: drops per reason, then the links with the highest p99 delay."""
    totals: defaultdict[str, int] = defaultdict(int)
    for counts in drops.values():
        for reason, count in counts.items():
            totals[reason] += count
    lines = ["## Drops per reason", ""]
    lines += [f"- {r}: {c}" for r, c in sorted(totals.items())] or ["- none reported"]
    lines += ["", f"## Links ({len(links)}; worst {min(worst, len(links))} by p99 delay)", "",
              "| link | received | lost | loss | p50 ms | p99 ms |", "|---|---:|---:|---:|---:|---:|"]
    ranked = sorted(links.items(), key=lambda kv: kv[1].delay_p99_ms, reverse=True)[:worst]
    lines += [f"| {s} → {d} | {k.received} | {k.lost} | {k.loss:.2%} | {k.delay_p50_ms:.2f} | {k.delay_p99_ms:.2f} |"
              for (s, d), k in ranked]
    return "\n".join(lines)


def family_fields(name: str) -> dict[str, list[str]]:
    """Numeric body fields per channel of an installed family ({} for one that is not installed)."""
    from gridswarm.errors import UnknownFamilyError
    from gridswarm.family import family

    try:
        fam = family(name)
    except UnknownFamilyError:
        return {}
    return {ch: [f for f, spec in mt.fields.items() if spec.kind in ("float", "int")]
            for ch, mt in fam.channels.items()}


def agent_order(agent: str) -> tuple[str, int, str]:
    """Sort key of agent ids: family, then numeric index (``kuramoto/2`` before ``kuramoto/10``)."""
    fam, _, index = agent.partition("/")
    return (fam, int(index) if index.isdigit() else -1, index)
