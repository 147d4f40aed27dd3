"""A run's result as its family judges it — the metrics and the phase-by-phase table — from its recording alone.

The same numbers go into ``summary.json`` (``metrics``), onto the terminal after ``gridswarm run`` / ``demo``, into
``gridswarm report`` and into each point of a sweep. A recording whose series cannot be read (an agent lost for
good) has no metrics, and says why instead.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from rich import box
from rich.table import Table

from gridswarm.config.scenario import Scenario, scenario_from_dict
from gridswarm.coordinator.record.reader import RecordingError, attachments
from gridswarm.errors import GridswarmError
from gridswarm.family import Family, Tracking, family

UNITS = {"_kw": "kW", "_pct": "%", "_s": "s"}  # a phase key's suffix → its unit (`Family.phases`)
_SPAN = ("phase", "t_start_s", "t_end_s")


def metrics_of(fam: Family, scenario: Scenario, mcap: Path) -> dict[str, Any]:
    """The family's metrics of one recorded run and, where it reads its runs by phase, ``phases``."""
    return judged(fam, scenario, mcap)[0]


def judged(fam: Family, scenario: Scenario, mcap: Path) -> tuple[dict[str, Any], Tracking | None]:
    """Metrics (with ``phases``) and requested-against-delivered of a recorded run, from one read of its series."""
    from gridswarm.coordinator.record.series import read_series

    population = fam.population(scenario)
    series = read_series(mcap, fam, population, scenario)
    phases = fam.phases(series, population)
    metrics = {**fam.metrics(series, population), **({"phases": phases} if phases else {})}
    return metrics, fam.tracking(series, population)


def recorded_scenario(path: Path) -> Scenario:
    """The scenario a recording ran, from its ``scenario.toml`` attachment."""
    text = attachments(path).get("scenario.toml")
    if text is None:
        raise RecordingError(path, "holds no scenario.toml attachment, so its family's metrics are unknown")
    return scenario_from_dict(tomllib.loads(text.decode()), source=f"{path}:scenario.toml", text=text.decode())


def results(scenario: Scenario, folder: Path) -> dict[str, Any]:
    """``{"metrics": …}``, or ``{"metrics_error": why}`` when the recording cannot give them."""
    fam = family(scenario.run.family)
    if not fam.metric_names or not scenario.record.enabled:
        return {}
    try:
        return {"metrics": metrics_of(fam, scenario, folder / "run.mcap")}
    except GridswarmError as exc:
        return {"metrics_error": str(exc)}


def _number(value: Any, unit: str) -> str:
    """A phase value as text without its unit: — where it has none, a string as it is."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, str):
        return value
    return {"%": f"{value:.2f}", "s": f"{value:.0f}"}.get(unit, f"{value:.4g}")


def _value(value: Any, unit: str) -> str:
    return f"{_number(value, unit)} {unit}".strip()


def _unit(key: str) -> str:
    return next((u for suffix, u in UNITS.items() if key.endswith(suffix)), "")


def _label(key: str) -> str:
    for suffix in UNITS:
        key = key.removesuffix(suffix)
    return key.replace("_", " ")


def _span(phases: list[dict[str, Any]]) -> tuple[float, str]:
    """Minutes for runs longer than ten of them, else seconds."""
    return (60.0, "min") if phases and phases[-1]["t_end_s"] > 600 else (1.0, "s")


def _columns(phases: list[dict[str, Any]]) -> list[str]:
    """The keys of the first phase (the regular one), in its order: the table's columns."""
    return [k for k in phases[0] if k not in _SPAN] if phases else []


def phase_table(phases: list[dict[str, Any]], title: str) -> tuple[Table, list[str]]:
    """The phases as a terminal table (one column per key of the first phase, its unit in the header) and one
    note line per phase with values of its own (e.g. what a fallback did)."""
    scale, unit = _span(phases)
    keys = _columns(phases)
    table = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, collapse_padding=True, pad_edge=False)
    table.add_column("phase", no_wrap=True)
    table.add_column(unit, justify="right")
    for k in keys:
        header = f"{_label(k)}\n{_unit(k)}"
        table.add_column(header, justify="right", min_width=max(map(len, header.split())))  # words stay whole
    notes = []
    for p in phases:
        table.add_row(str(p["phase"]), f"{p['t_start_s'] / scale:g}–{p['t_end_s'] / scale:g}",
                      *(_number(p.get(k), _unit(k)) for k in keys))
        own = [f"{_label(k)} {_value(v, _unit(k))}" for k, v in p.items() if k not in (*_SPAN, *keys) and v is not None]
        if own:
            notes.append(f"{p['phase']}: {' · '.join(own)}")
    return table, notes


def phase_markdown(phases: list[dict[str, Any]]) -> str:
    """The phases as one Markdown table (every key a column, — where a phase has no value)."""
    scale, unit = _span(phases)
    keys = list(dict.fromkeys(k for p in phases for k in p if k not in _SPAN))  # every key: markdown is wide
    head = ["phase", f"time ({unit})", *(f"{_label(k)} ({_unit(k)})" if _unit(k) else _label(k) for k in keys)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in phases:
        cells = [str(p["phase"]), f"{p['t_start_s'] / scale:g}–{p['t_end_s'] / scale:g}",
                 *(_number(p.get(k), _unit(k)) for k in keys)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
