"""``gridswarm report``: report.md with tables and PNG figures, and report.json, from a recording alone.

Metrics come from `report_metrics`; this module only draws (matplotlib, Agg backend — no display needed) and
writes. Figures, one quantity per axis with its unit: requested against delivered where the family follows a
reference, every numeric field over time (up to ``MAX_LINES`` agents and the population's — circular, for angles —
mean), the order parameter, the final phase circle, aggregates, the references (one axis each) and link delays.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from gridswarm.circular import order_parameter
from gridswarm.coordinator.report.metrics import R_LOCK, Recorded, circular_means, metrics, read_recording
from gridswarm.coordinator.report.outcome import judged, phase_markdown, recorded_scenario
from gridswarm.coordinator.report.summary_table import elided
from gridswarm.coordinator.view.convert import ANGLE_FIELDS, SUM_FIELDS
from gridswarm.errors import GridswarmError
from gridswarm.family import Tracking, family

MAX_LINES = 24


def write_report(path: str | Path, out: Path) -> dict[str, Any]:
    import matplotlib

    matplotlib.use("Agg")
    out.mkdir(parents=True, exist_ok=True)
    rec = read_recording(path)
    result = metrics(rec)
    tracking = None
    try:
        fam = family(rec.run["family"]) if "family" in rec.run else None
        if fam is not None and fam.metric_names:
            result["family_metrics"], tracking = judged(fam, recorded_scenario(Path(path)), Path(path))
    except GridswarmError as exc:  # the report still shows what the recording holds
        result["family_metrics_error"] = str(exc)
    figures = _figures(rec, out, tracking)
    (out / "report.json").write_text(json.dumps(result, indent=2))
    (out / "report.md").write_text(_markdown(path, result, figures))
    return result


def field_doc(fam: str, channel: str, name: str) -> str:
    """What a body field means, with its unit, as its message type declares it ("indoor temperature, °C")."""
    try:
        spec = family(fam).channels[channel].fields.get(name)
    except (GridswarmError, KeyError):
        return ""
    return spec.doc if spec is not None else ""


def _figures(rec: Recorded, out: Path, tracking: Tracking | None) -> list[tuple[str, str]]:
    """(caption, file name) of every figure written: one quantity per axis, its unit in the label."""
    import matplotlib.pyplot as plt

    figs: list[tuple[str, str]] = []

    def save(fig: Any, name: str, caption: str) -> None:
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        figs.append((caption, name))

    if tracking is not None:
        save(_tracking_figure(plt, tracking), "demand_vs_delivered.png",
             f"requested against delivered: {tracking.quantity}")
    for (fam, channel, name), s in rec.fields.items():
        doc = field_doc(fam, channel, name)
        angle = name in ANGLE_FIELDS
        fig, ax = plt.subplots(figsize=(7, 3.2))
        ax.plot(s.t_sim, s.values[:, :MAX_LINES], lw=0.8, alpha=0.7)
        mean = circular_means(s.values) if angle else np.nanmean(s.values, axis=1)
        ax.plot(s.t_sim, mean, "k", lw=1.6, label="circular mean" if angle else "mean")
        ax.set(xlabel="simulated time (s)", ylabel=f"{name}: {doc}" if doc else name,
               title=f"{fam} {channel}.{name} ({len(s.ids)} agents)")
        ax.legend(loc="best")
        save(fig, f"{fam}_{channel}_{name}.png", f"{fam} {channel}.{name} over time")
        if angle:
            fig, ax = plt.subplots(figsize=(7, 3.2))
            ax.plot(s.t_sim, order_parameter(s.values), "C0", label="R")
            ax.axhline(R_LOCK, color="grey", ls=":", lw=0.8, label=f"lock threshold {R_LOCK}")
            ax.set(xlabel="simulated time (s)", ylabel="order parameter R (1 = in phase)", ylim=(0, 1.05))
            ax.legend(loc="best")
            save(fig, f"{fam}_{name}_order_parameter.png", f"order parameter R of {name}")
            fig, ax = plt.subplots(figsize=(3.6, 3.6))
            a = np.linspace(0, 2 * np.pi, 200)
            ax.plot(np.cos(a), np.sin(a), color="grey", lw=0.8)
            last = s.values[-1]
            ax.scatter(np.cos(last), np.sin(last), c=np.arange(len(last)), cmap="tab10", s=24)
            ax.set(aspect="equal", title=f"{name} at t = {s.t_sim[-1]:g} s", xticks=[], yticks=[])
            save(fig, f"{fam}_{name}_circle.png", f"{name} circle at the end")
        if name in SUM_FIELDS:
            fig, ax = plt.subplots(figsize=(7, 3.2))
            ax.plot(s.t_sim, np.nansum(s.values, axis=1), "C1")
            ax.set(xlabel="simulated time (s)", ylabel=f"Σ {name} over agents" + (f" ({doc})" if doc else ""))
            save(fig, f"{fam}_{name}_sum.png", f"aggregate Σ {name}")
    if rec.refs:
        save(_references_figure(plt, rec), "references.png", "the references in force, one per axis")
    if rec.links:
        p99 = np.array([v["delay_p99_ms"] for v in rec.links.values()])
        fig, ax = plt.subplots(figsize=(6, 3))
        ax.hist(p99, bins=30, color="C2")
        ax.set(xlabel="p99 delay per link (ms)", ylabel="links", title=f"{len(p99)} links, last report")
        save(fig, "links_delay.png", "p99 delay per link")
    return figs


def _tracking_figure(plt: Any, tr: Tracking) -> Any:
    """Requested and delivered on one axis (same quantity, same unit), the raw signal beneath; stretches where
    nothing is requested (e.g. the utility's signal lost) shaded."""
    minutes = tr.t[-1] > 600
    t = tr.t / 60.0 if minutes else tr.t
    fig, ax = plt.subplots(figsize=(8, 4.0))
    ax.plot(t, tr.signal, color="0.7", lw=0.7, label=tr.signal_name)
    ax.plot(t, tr.delivered, "C0", lw=1.6, label=f"delivered {tr.quantity}")
    ax.plot(t, tr.requested, "C3", ls="--", lw=1.4, label="requested")
    unrequested = np.isnan(tr.requested)
    ax.fill_between(t, 0, 1, where=unrequested, color="C1", alpha=0.12, transform=ax.get_xaxis_transform(),
                    label="nothing requested (fallback)" if unrequested.any() else None)
    ax.set(xlabel=f"simulated time ({'min' if minutes else 's'})", ylabel=f"power ({tr.unit})",
           title=f"requested vs delivered: {tr.quantity}")
    ax.set_ylim(bottom=0)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=4, fontsize=8, frameon=False)  # off the data
    return fig


def _references_figure(plt: Any, rec: Recorded) -> Any:
    names = sorted(rec.refs)
    fig, axes = plt.subplots(len(names), 1, figsize=(7, 1.4 + 1.1 * len(names)), sharex=True, squeeze=False)
    for ax, n in zip(axes[:, 0], names, strict=True):
        t, v = rec.refs[n]
        ax.step(t, v, where="post", color="C3", lw=1)
        ax.set_ylabel(n, rotation=0, ha="right", va="center")
    axes[-1, 0].set_xlabel("simulated time (s)")
    return fig


def _table(headers: list[str], rows: list[list[Any]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


NOISE = 1e-9  # a float this close to zero is rounding, not a result: shown as 0


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "0" if abs(value) < NOISE else f"{value:.4g}"
    if isinstance(value, dict):
        return ", ".join(f"{k}: {v}" for k, v in value.items()) or "—"
    return "—" if value is None else str(value)


def _family_part(m: dict[str, Any]) -> list[str]:
    """The family's own metrics and phases (the numbers `gridswarm run` prints and summary.json holds)."""
    if "family_metrics_error" in m:
        return ["## Family metrics", "", f"Not computed: {m['family_metrics_error']}", ""]
    fm = dict(m.get("family_metrics", {}))
    if not fm:
        return []
    phases = fm.pop("phases", [])
    part = ["## Family metrics", "", _table(["metric", "value"], [[k, v] for k, v in fm.items()]), ""]
    if phases:
        part += ["### Phase by phase", "", phase_markdown(phases), ""]
    return part


def _markdown(path: str | Path, m: dict[str, Any], figures: list[tuple[str, str]]) -> str:
    run = m["run"]
    head, hidden, tail = elided(m["agents"], 16)

    def agent_rows(agents: list[dict[str, Any]]) -> list[list[Any]]:
        return [[a["id"], a["state"], a["published"], a["received"], a["dropped"], a["overruns"], a["steps"]]
                for a in agents]

    family_part = _family_part(m)
    parts = [
        f"# Report: {run.get('run_id', Path(path).stem)}", "",
        f"From `{path}` alone: {run['recorded_messages']} messages on {run['keys']} keys over "
        f"{run['wall_span_s']:.2f} s of wall time; family `{run.get('family', '?')}`, mode `{run.get('mode', '?')}`, "
        f"dt = {run.get('dt', '?')} s, {run.get('steps', '?')} steps, seed {run.get('seed', '?')}; "
        f"{run['rejected_payloads']} payloads rejected at the recorder.", "",
        "## Agents", "",
        _table(["agent", "state", "published", "received", "dropped", "overruns", "steps"],
               agent_rows(head) + ([["…", f"{hidden} more agents", *[""] * 5]] if hidden else []) + agent_rows(tail)),
        "", *family_part,
        "## Fields at the end", "",
        "Angles (phase, θ, δ): circular mean and circular standard deviation √(−2 ln R); — where the angles are "
        "spread evenly (R ≈ 0) and have no mean direction.", "",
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
