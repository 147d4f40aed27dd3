"""After an attacked run: the attacker's log held against the recording, and what the receivers detected.

The attacker logs a digest of every message it sent (`gridswarm.coordinator.attack.attacker`); the recorder, subscribed
to ``gs/<run>/**``, stored what travelled on the bus (a payload it could not validate on ``<key>#rejected``).
Matching the two shows that every injection is on record, how long after the genuine message it was sent, and
which copy of a contested seq the recorder heard first — a stand-in for the race every receiver runs (the first
copy of a seq is the one it keeps). The agents' last link reports (also on record) say, per link, how many
messages came twice (``duplicated``) or after a newer one (``reordered``: a forgery too late to matter).
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from gridswarm.coordinator.attack.attacker import LOG, REPORT, digest
from gridswarm.coordinator.record.reader import REJECTED_SUFFIX, iter_messages
from gridswarm.names import split_key


def read_log(out: Path) -> list[dict[str, Any]]:
    """Every injected message, in the order sent."""
    path = out / LOG
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def audit(mcap: Path, log: list[dict[str, Any]]) -> dict[str, Any]:
    """``in_recording``: injections whose exact bytes the recorder stored; ``contested``: forgeries sharing their
    key and seq with a genuine message, ``first_copy``: those the recorder heard before the genuine one;
    ``send_delay_ms``: forgery sent − genuine message published (p50, p99, max); ``links``: per listener and
    attacked source, the receiver's duplicated and reordered counts."""
    keys = {line["key"] for line in log} | {line["genuine_key"] for line in log}
    forged = {line["digest"] for line in log}
    recorded: set[str] = set()
    copies: defaultdict[tuple[str, int], list[str]] = defaultdict(list)  # (key, seq) → digests, as recorded
    t_pub: dict[tuple[str, int], int] = {}  # genuine publish time per (key, seq)
    links: dict[str, dict[str, Any]] = {}
    if mcap.exists() and keys:
        for msg in iter_messages(mcap):
            topic = msg.topic.removesuffix(REJECTED_SUFFIX)
            env = msg.envelope
            if env is not None and env.type == "agent.links":
                links[f"{env.src}:{env.body.get('channel', '?')}"] = env.body  # the last report wins
            if topic not in keys:
                continue
            d = digest(msg.raw)
            recorded.add(d)
            if env is not None:
                copies[(topic, env.seq)].append(d)
                if d not in forged:
                    t_pub.setdefault((topic, env.seq), env.t_pub)
    contested = [line for line in log if line["kind"] != "replay" and (line["key"], line["seq"]) in t_pub]
    delays = [(line["t_wall_ns"] - t_pub[g]) / 1e6 for line in log
              if (g := (line["genuine_key"], line["genuine_seq"])) in t_pub]
    return {
        "injected": len(log),
        "in_recording": sum(line["digest"] in recorded for line in log),
        "contested": len(contested),
        "first_copy": sum(copies[(line["key"], line["seq"])][0] == line["digest"] for line in contested),
        "send_delay_ms": [round(float(v), 3) for v in np.percentile(delays, [50, 99, 100])] if delays else [],
        "links": _attacked_links(links, {split_key(k)[1] for k in keys if split_key(k)}),
    }


def _attacked_links(reports: dict[str, dict[str, Any]], sources: set[str]) -> dict[str, dict[str, dict[str, int]]]:
    out: dict[str, dict[str, dict[str, int]]] = {}
    for who, body in sorted(reports.items()):
        for i, src in enumerate(body.get("src", [])):
            if src in sources:
                out.setdefault(who, {})[src] = {"duplicated": int(body["duplicated"][i]),
                                                "reordered": int(body["reordered"][i])}
    return out


def detections(summary: dict[str, Any]) -> dict[str, Any]:
    """Drops per reason as each receiver counted them (`gridswarm.wire.Drop`), and their total over agents."""
    receivers = {a["id"]: dict(a.get("dropped", {})) for a in summary.get("agents", [])}
    total: Counter[str] = Counter()
    for counts in receivers.values():
        total.update(counts)
    coordinator = dict(summary.get("coordinator", {}).get("dropped", {}))
    return {"agents_total": dict(total), "agents": receivers, "coordinator": coordinator}


def attack_section(out: Path, summary: dict[str, Any]) -> dict[str, Any]:
    """The ``attacks`` section of summary.json: the attacker's counts, the receivers' detections, the audit."""
    report_path = out / REPORT
    report = json.loads(report_path.read_text()) if report_path.exists() else {"session": "no report"}
    return {**report, "detected": detections(summary), "recording": audit(out / "run.mcap", read_log(out))}
