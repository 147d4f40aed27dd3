"""Metrics of a run computed from its recording alone — never from the memory of the run.

One pass over the file (`record.bulk`, batch-decoded) gathers every envelope per key; from those come the run's
counts, each agent's state trajectories (first copy of a repeated seq kept, seq order — as
`record.reader.trajectories`), the closing reports the agents published (``agent.status``), the last link
measurements (``agent.links``), the coordinator's references, and the family's thesis metrics:

  * angle fields (phase, θ, δ): the order parameter R(t) = |(1/N) Σ_j e^{iθ_j}| (thesis Figs. 4.5, 4.9), its final
    value and the lock time — the first time after the last reference change from which R stays ≥ ``R_LOCK``;
  * sum fields (P, s): the aggregate Σ_j over agents (thesis §3.4, P_agg) and, when a reference of the same
    field exists (``<field>_ref``, or ``P_ref`` for ``s``), its RMS tracking error;
  * every numeric field: mean, spread (std across agents) and range at the end — circular mean and circular
    standard deviation for angles, whose arithmetic mean jumps at the 2π wrap.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gridswarm import messages
from gridswarm.circular import mean_phase, order_parameter
from gridswarm.coordinator.record.bulk import decode_all, iter_batches, time_bounds
from gridswarm.coordinator.record.reader import REJECTED_SUFFIX, metadata
from gridswarm.coordinator.view.convert import ANGLE_FIELDS, SUM_FIELDS, agent_order
from gridswarm.names import COORDINATOR, family_of, split_key

R_LOCK = 0.95


@dataclass
class FieldGrid:
    """One field of every agent of a family on a common step grid (unlike `gridswarm.series.Series`, steps some
    agent missed are kept, as NaN): ``values`` (steps, N), NaN where unheard."""

    t_sim: np.ndarray
    ids: list[str]
    values: np.ndarray


@dataclass
class Recorded:
    """What one pass over a recording holds, ready for metrics and plots."""

    run: dict[str, str]
    first_ns: int
    last_ns: int
    counts: Counter[str] = field(default_factory=Counter)  # per key
    rejected: Counter[str] = field(default_factory=Counter)  # per key (payloads the recorder kept verbatim)
    fields: dict[tuple[str, str, str], FieldGrid] = field(default_factory=dict)  # (family, channel, field)
    status: dict[str, dict[str, Any]] = field(default_factory=dict)  # agent → its closing report body
    links: dict[tuple[str, str], dict[str, float]] = field(default_factory=dict)  # (src, dst) → last measurement
    refs: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # name → (t_sim, value)


def read_recording(path: str | Path) -> Recorded:
    first, last = time_bounds(path)
    rec = Recorded(metadata(path).get("gridswarm.run", {}), first, last)
    states: defaultdict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)  # (agent, channel)
    ref_rows: defaultdict[str, list[tuple[float, float]]] = defaultdict(list)
    for batches in iter_batches(path):
        for b in batches:
            rec.counts[b.topic] += len(b)
            agent, channel = _agent_channel(b.topic)
            for m in decode_all(b):
                kind = m["type"]
                if agent == COORDINATOR:
                    if kind in (messages.TICK.name, messages.REF.name):  # the references in force, as sent
                        for name, value in m["body"]["refs"].items():
                            ref_rows[name].append((m["t_sim"], float(value)))
                elif kind == messages.AGENT_STATUS.name:
                    rec.status[agent] = m["body"]
                elif kind == messages.LINKS.name:
                    _links(rec, agent, m["body"])
                elif agent:
                    states[(agent, channel)].append(m)
    _rejected(path, rec)
    rec.refs = {n: (np.array([r[0] for r in rows]), np.array([r[1] for r in rows])) for n, rows in ref_rows.items()}
    _fields(rec, states)
    return rec


def _agent_channel(topic: str) -> tuple[str, str]:
    parts = split_key(topic)
    if parts is not None:
        return parts[1], parts[2]
    bits = topic.split("/")
    return (COORDINATOR, bits[3]) if len(bits) == 4 and bits[2] == "coord" else ("", "")


def _links(rec: Recorded, dst: str, body: dict[str, Any]) -> None:
    for i, src in enumerate(body["src"]):
        received, lost = body["received"][i], body["lost"][i]
        rec.links[(src, dst)] = {
            "received": received, "lost": lost, "duplicated": body["duplicated"][i],
            "reordered": body["reordered"][i], "loss": lost / (received + lost) if received + lost else 0.0,
            "delay_p50_ms": body["delay_p50_ms"][i], "delay_p99_ms": body["delay_p99_ms"][i],
            "delay_max_ms": body["delay_max_ms"][i],
        }


def _rejected(path: str | Path, rec: Recorded) -> None:
    from gridswarm.coordinator.record.reader import iter_messages

    for m in iter_messages(path, topics=f"*{REJECTED_SUFFIX}"):
        rec.rejected[m.topic.removesuffix(REJECTED_SUFFIX)] += 1


def _fields(rec: Recorded, states: dict[tuple[str, str], list[dict[str, Any]]]) -> None:
    """Per (family, channel, field): a (steps, N) grid over the union of seqs, agents in index order."""
    grouped: defaultdict[tuple[str, str], list[str]] = defaultdict(list)
    for agent, channel in states:
        grouped[(family_of(agent), channel)].append(agent)
    for (fam, channel), agents in grouped.items():
        agents.sort(key=agent_order)
        per_agent = {}
        for a in agents:
            msgs = states[(a, channel)]
            seq = np.array([m["seq"] for m in msgs])
            _, first = np.unique(seq, return_index=True)  # first copy of each seq, in seq order
            per_agent[a] = [msgs[i] for i in first]
        steps = np.unique(np.concatenate([[m["seq"] for m in ms] for ms in per_agent.values()]))
        row = {s: i for i, s in enumerate(steps)}
        t_sim = np.full(len(steps), np.nan)
        names = [k for k, v in per_agent[agents[0]][0]["body"].items()
                 if isinstance(v, (int, float)) and not isinstance(v, bool)]
        grids = {n: np.full((len(steps), len(agents)), np.nan) for n in names}
        for j, a in enumerate(agents):
            rows = np.array([row[m["seq"]] for m in per_agent[a]])
            t_sim[rows] = [m["t_sim"] for m in per_agent[a]]
            for n in names:
                grids[n][rows, j] = [m["body"].get(n, np.nan) for m in per_agent[a]]
        for n in names:
            rec.fields[(fam, channel, n)] = FieldGrid(t_sim, agents, grids[n])


SPREAD = 1e-9  # an order parameter below this is rounding: the angles are spread evenly, with no mean direction


def circular_means(angles: np.ndarray) -> np.ndarray:
    """Mean direction per row, rad in [0, 2π) (NaN columns left out); NaN where the angles are spread evenly
    (R < ``SPREAD``) and have no mean direction."""
    return np.where(order_parameter(angles, axis=1) < SPREAD, np.nan, np.mod(mean_phase(angles, axis=1), 2 * np.pi))


def circular_mean(angles: np.ndarray) -> float | None:
    """Mean direction of one row of angles, rad; None when they have none (evenly spread)."""
    mean = float(circular_means(angles[None, :])[0])
    return None if np.isnan(mean) else mean


def circular_std(angles: np.ndarray) -> float | None:
    """Circular standard deviation sqrt(−2 ln R), rad, of one row of angles; None when evenly spread (R → 0)."""
    r = float(order_parameter(angles))
    return float(np.sqrt(-2.0 * np.log(r))) if r >= SPREAD else None


def lock_time(t: np.ndarray, r: np.ndarray, after: float) -> float | None:
    """First time ≥ ``after`` from which R stays ≥ R_LOCK to the end; None if it never locks."""
    below = np.flatnonzero((r < R_LOCK) | (t < after))
    start = 0 if not len(below) else below[-1] + 1
    return float(t[start]) if start < len(t) else None


def metrics(rec: Recorded) -> dict[str, Any]:
    agents = sorted({a for a in rec.status} | {_agent_channel(k)[0] for k in rec.counts
                                                if _agent_channel(k)[0] not in ("", COORDINATOR)}, key=agent_order)
    per_agent = []
    for a in agents:
        mine = {k: c for k, c in rec.counts.items() if _agent_channel(k)[0] == a}
        st = rec.status.get(a, {})
        per_agent.append({
            "id": a, "published": sum(c for k, c in mine.items() if not k.endswith("/status")),
            "recorded_by_key": mine, "received": st.get("received"), "dropped": st.get("dropped", {}),
            "overruns": st.get("overruns"), "steps": st.get("steps"), "state": st.get("state", "no report"),
        })
    drops: Counter[str] = Counter()
    for st in rec.status.values():
        drops.update({k: int(v) for k, v in st.get("dropped", {}).items()})
    out: dict[str, Any] = {
        "run": {**rec.run, "recorded_messages": sum(rec.counts.values()), "keys": len(rec.counts),
                "wall_span_s": (rec.last_ns - rec.first_ns) / 1e9, "rejected_payloads": sum(rec.rejected.values())},
        "agents": per_agent,
        "drops_by_reason": dict(drops),
        "communication": _communication(rec),
        "fields": {},
        "references": {n: {"first": float(v[0]), "last": float(v[-1]), "changes": int((np.diff(v) != 0).sum())}
                       for n, (_, v) in rec.refs.items()},
    }
    last_change = max((float(t[1:][np.diff(v) != 0].max()) for t, v in rec.refs.values() if (np.diff(v) != 0).any()),
                      default=0.0)
    for (fam, channel, name), s in rec.fields.items():
        end = s.values[-1]
        angle = name in ANGLE_FIELDS  # an angle's mean and spread are circular: 0.1 and 2π − 0.1 are close
        m: dict[str, Any] = {"final_mean": circular_mean(end) if angle else float(np.nanmean(end)),
                             "final_std": circular_std(end) if angle else float(np.nanstd(end)),
                             "final_min": float(np.nanmin(end)), "final_max": float(np.nanmax(end)),
                             "steps": len(s.t_sim), "agents": len(s.ids), "circular": angle}
        if name in ANGLE_FIELDS:
            r = order_parameter(s.values)
            m["order_parameter"] = {"final": float(r[-1]), "min": float(r.min()), "max": float(r.max()),
                                    "lock_threshold": R_LOCK, "after_s": last_change,
                                    "lock_time_s": lock_time(s.t_sim, r, last_change)}
        if name in SUM_FIELDS:
            total = np.nansum(s.values, axis=1)
            m["sum"] = {"final": float(total[-1]), "mean": float(total.mean())}
            ref = rec.refs.get(f"{name}_ref") or (rec.refs.get("P_ref") if name == "s" else None)
            if ref is not None:
                tracked = np.interp(s.t_sim, ref[0], ref[1])
                m["sum"]["rms_error_vs_ref"] = float(np.sqrt(np.mean((total - tracked) ** 2)))
        out["fields"][f"{fam}.{channel}.{name}"] = m
    return out


def _communication(rec: Recorded) -> dict[str, Any]:
    if not rec.links:
        return {"links": 0}
    vals = list(rec.links.values())
    received, lost = sum(v["received"] for v in vals), sum(v["lost"] for v in vals)
    return {
        "links": len(vals), "received": received, "lost": lost, "loss": lost / (received + lost) if received else 0,
        "duplicated": sum(v["duplicated"] for v in vals), "reordered": sum(v["reordered"] for v in vals),
        "delay_p50_ms_median": float(np.median([v["delay_p50_ms"] for v in vals])),
        "delay_p99_ms_max": float(max(v["delay_p99_ms"] for v in vals)),
        "delay_max_ms": float(max(v["delay_max_ms"] for v in vals)),
    }
