"""``gridswarm info RUN.mcap``: the ``mcap info`` of this project — agents, channels, counts, time span, scenario."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from gridswarm.coordinator.record.bulk import time_bounds
from gridswarm.coordinator.record.reader import REJECTED_SUFFIX, attachments, is_complete, iter_messages, metadata
from gridswarm.coordinator.view.convert import agent_order
from gridswarm.names import family_of, split_key


def _channel_counts(path: str | Path) -> tuple[dict[str, int], dict[str, str]]:
    """Messages per topic and the message type (schema name) of each, from the summary when there is one."""
    counts: Counter[str] = Counter()
    types: dict[str, str] = {}
    if is_complete(path):
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        if summary is not None and summary.statistics is not None:
            for cid, n in summary.statistics.channel_message_counts.items():
                ch = summary.channels[cid]
                counts[ch.topic] += n
                schema = summary.schemas.get(ch.schema_id)
                types[ch.topic] = schema.name if schema else "(raw)"
            return dict(counts), types
    for m in iter_messages(path):
        counts[m.topic] += 1
        types.setdefault(m.topic, m.envelope.type if m.envelope else "(raw)")
    return dict(counts), types


def recording_info(path: str | Path) -> dict[str, Any]:
    counts, types = _channel_counts(path)
    meta = metadata(path)
    agents: defaultdict[str, dict[str, int]] = defaultdict(dict)
    coordinator: dict[str, int] = {}
    rejected = {t.removesuffix(REJECTED_SUFFIX): n for t, n in counts.items() if t.endswith(REJECTED_SUFFIX)}
    for topic, n in counts.items():
        parts = split_key(topic)
        if parts is not None:
            agents[parts[1]][parts[2]] = n
        elif not topic.endswith(REJECTED_SUFFIX):
            coordinator[topic.rsplit("/", 1)[-1]] = n
    first, last = time_bounds(path)
    families = Counter(family_of(a) for a in agents)
    scenario = attachments(path).get("scenario.toml", b"").decode(errors="replace")
    return {
        "path": str(path), "bytes": Path(path).stat().st_size, "complete": is_complete(path),
        "run": meta.get("gridswarm.run", {}), "versions": meta.get("gridswarm.versions", {}),
        "messages": sum(counts.values()), "keys": len(counts), "start_ns": first, "end_ns": last,
        "duration_s": (last - first) / 1e9, "families": dict(families),
        "agents": {a: agents[a] for a in sorted(agents, key=agent_order)}, "coordinator": coordinator,
        "types": _per_type(counts, types),
        "rejected": rejected, "scenario": scenario,
    }


def _per_type(counts: dict[str, int], types: dict[str, str]) -> dict[str, int]:
    out: Counter[str] = Counter()
    for topic, n in counts.items():
        out[types[topic]] += n
    return dict(out)


def format_info(data: dict[str, Any]) -> str:
    run = data["run"]
    agents = data["agents"]
    channels = sorted({ch for chs in agents.values() for ch in chs})
    lines = [
        f"recording: {data['path']} ({data['bytes']} bytes, {'complete' if data['complete'] else 'truncated'})",
        f"run:       {run.get('run_id', '?')}  family {run.get('family', '?')}  mode {run.get('mode', '?')}  "
        f"seed {run.get('seed', '?')}  dt {run.get('dt', '?')} s  steps {run.get('steps', '?')}",
        f"messages:  {data['messages']} on {data['keys']} keys over {data['duration_s']:.3f} s",
        f"agents:    {len(agents)} ({', '.join(f'{f}: {n}' for f, n in data['families'].items())})",
        f"channels:  {', '.join(channels) or '—'}; coordinator: "
        + (", ".join(f"{c} {n}" for c, n in sorted(data["coordinator"].items())) or "—"),
        "types:     " + ", ".join(f"{t} {n}" for t, n in sorted(data["types"].items())),
        f"rejected:  {sum(data['rejected'].values())}",
    ]
    shown = list(agents.items())
    if len(shown) > 12:
        shown = [*shown[:6], ("…", {}), *shown[-6:]]
    width = max((len(a) for a, _ in shown), default=5)
    lines += ["", f"  {'agent'.ljust(width)}  " + "  ".join(c.rjust(8) for c in channels)]
    lines += [f"  {a.ljust(width)}  " + "  ".join(str(chs.get(c, "")).rjust(8) for c in channels) for a, chs in shown]
    if data["scenario"]:
        lines += ["", "scenario:", *("  " + s for s in data["scenario"].strip().splitlines())]
    return "\n".join(lines)
