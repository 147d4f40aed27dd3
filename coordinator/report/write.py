"""``gridswarm report``: report.md with tables and PNG figures, and report.json, from a recording alone.

Metrics come from `report_metrics`; this module only draws (matplotlib, Agg backend — no display needed) and
writes. Figures: every numeric field over time (up to ``MAX_LINES`` agents and the population mean), the order
parameter against the references, the final phase circle, aggregates against references, and link delays.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from gridswarm.circular import order_parameter
from gridswarm.coordinator.report.metrics import R_LOCK, Recorded, metrics, read_recording
from gridswarm.coordinator.view.convert import ANGLE_FIELDS, SUM_FIELDS

MAX_LINES = 24


def write_report(path: str | Path, out: Path) -> dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    out.mkdir(parents=True, exist_ok=True)
    rec = read_recording(path)
    result = metrics(rec)
    figures = _figures(rec, out)
    (out / "report.json").write_text(json.dumps(result, indent=2))
    (out / "report.md").write_text(_markdown(path, result, figures))
    return result


def _figures(rec: Recorded, out: Path) -> list[tuple[str, str]]:
    """(caption, file name) of every figure written."""
    import matplotlib.pyplot as plt

    figs: list[tuple[str, str]] = []

    def save(fig: Any, name: str, caption: str) -> None:
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        figs.append((caption, name))

    for (fam, channel, name), s in rec.fields.items():
        fig, ax = plt.subplots(figsize=(7, 3.2))
        ax.plot(s.t_sim, s.values[:, :MAX_LINES], lw=0.8, alpha=0.7)
        ax.plot(s.t_sim, np.nanmean(s.values, axis=1), "k", lw=1.6, label="mean")
        ax.set(xlabel="simulated time (s)", ylabel=name, title=f"{fam} {channel}.{name} ({len(s.ids)} agents)")
        ax.legend(loc="best")
        save(fig, f"{fam}_{channel}_{name}.png", f"{fam} {channel}.{name} over time")
        if name in ANGLE_FIELDS:
            fig, ax = plt.subplots(figsize=(7, 3.2))
            ax.plot(s.t_sim, order_parameter(s.values), "C0", label="R")
            ax.axhline(R_LOCK, color="grey", ls=":", lw=0.8)
            ax.set(xlabel="simulated time (s)", ylabel="order parameter R", ylim=(0, 1.05))
            _refs(ax, rec)
            save(fig, f"{fam}_{name}_order_parameter.png", f"order parameter R of {name} (and references)")
            fig, ax = plt.subplots(figsize=(3.6, 3.6))
            a = np.linspace(0, 2 * np.pi, 200)
            ax.plot(np.cos(a), np.sin(a), color="grey", lw=0.8)
            last = s.values[-1]
            ax.scatter(np.cos(last), np.sin(last), c=np.arange(len(last)), cmap="tab10", s=24)
            ax.set(aspect="equal", title=f"{name} at t = {s.t_sim[-1]:g} s", xticks=[], yticks=[])
            save(fig, f"{fam}_{name}_circle.png", f"{name} circle at the end")
        if name in SUM_FIELDS:
            fig, ax = plt.subplots(figsize=(7, 3.2))
            ax.plot(s.t_sim, np.nansum(s.values, axis=1), "C1", label=f"Σ {name}")
            ax.set(xlabel="simulated time (s)", ylabel=f"Σ {name}")
            _refs(ax, rec)
            save(fig, f"{fam}_{name}_sum.png", f"aggregate Σ {name} against the references")
    if rec.links:
        p99 = np.array([v["delay_p99_ms"] for v in rec.links.values()])
        fig, ax = plt.subplots(figsize=(6, 3))
        ax.hist(p99, bins=30, color="C2")
        ax.set(xlabel="p99 delay per link (ms)", ylabel="links", title=f"{len(p99)} links, last report")
        save(fig, "links_delay.png", "p99 delay per link")
    return figs


def _refs(ax: Any, rec: Recorded) -> None:
    if rec.refs:
        twin = ax.twinx()
        for i, (n, (t, v)) in enumerate(rec.refs.items()):
            twin.step(t, v, where="post", color=f"C{i + 3}", ls="--", lw=1, label=f"ref {n}")
        twin.set_ylabel("reference")
        twin.legend(loc="lower right")


def _table(headers: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, dict):
        return ", ".join(f"{k}: {v}" for k, v in value.items()) or "—"
    return "—" if value is None else str(value)


def _markdown(path: str | Path, m: dict[str, Any], figures: list[tuple[str, str]]) -> str:
    run = m["run"]
    agents = m["agents"] if len(m["agents"]) <= 16 else m["agents"][:8] + m["agents"][-8:]
    parts = [
        f"# Report: {run.get('run_id', Path(path).stem)}", "",
        f"From `{path}` alone: {run['recorded_messages']} messages on {run['keys']} keys over "
        f"{run['wall_span_s']:.2f} s of wall time; family `{run.get('family', '?')}`, mode `{run.get('mode', '?')}`, "
        f"dt = {run.get('dt', '?')} s, {run.get('steps', '?')} steps, seed {run.get('seed', '?')}; "
        f"{run['rejected_payloads']} payloads rejected at the recorder.", "",
        "## Agents", "",
        _table(["agent", "state", "published", "received", "dropped", "overruns", "steps"],
               [[a["id"], a["state"], a["published"], a["received"], a["dropped"], a["overruns"], a["steps"]]
                for a in agents]), "",
        "## Family metrics", "",
        _table(["field", "final mean", "final std", "min", "max", "R final", "lock time (s)", "Σ final"],
               [[k, v["final_mean"], v["final_std"], v["final_min"], v["final_max"],
                 v.get("order_parameter", {}).get("final"), v.get("order_parameter", {}).get("lock_time_s"),
                 v.get("sum", {}).get("final")] for k, v in m["fields"].items()]), "",
        f"Lock time: first time after the last reference change from which R stays ≥ {R_LOCK}.", "",
        "## Communication", "",
        _table(list(m["communication"]), [list(m["communication"].values())]), "",
        "## Drops per reason (agents' closing reports)", "",
        _table(["reason", "count"], [[k, v] for k, v in sorted(m["drops_by_reason"].items())]) if m["drops_by_reason"]
        else "none reported", "",
        "## References", "",
        _table(["name", "first", "last", "changes"], [[n, r["first"], r["last"], r["changes"]]
                                                       for n, r in m["references"].items()]), "",
        "## Figures", "",
    ]
    parts += [f"![{caption}]({name})\n" for caption, name in figures]
    return "\n".join(parts)
