"""Parameter sweeps over network impairments: every grid point is one run, its family's metrics computed from the
series read back from its recording, the whole grid a table and a heat map of one of them.

Grid axes are ``name=v1,v2,…`` with units: ``delay=0,100ms,0.25s`` (emulated constant delay on every
communication link), ``loss=0,5%,0.1`` (Bernoulli loss), ``jitter=0,50ms`` (uniform jitter) — or any scenario
value by its dotted path (``kuramoto.coupling=1,2,4``). Before the first point runs, the metric must be one the
family names and every axis must change the scenario the run executes.
"""

from __future__ import annotations

import itertools
import json
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.report.outcome import metrics_of
from gridswarm.errors import ConfigError, UsageError
from gridswarm.family import Family, family

_UNITS = {"ms": 1e-3, "s": 1.0, "%": 1e-2, "": 1.0}
_NET_AXES = {"delay": "delay_s", "loss": "loss", "jitter": "jitter_s"}


class SweepError(UsageError):
    """A grid that cannot run as asked (an axis, a metric): refused before its first point."""


@dataclass(frozen=True)
class Axis:
    name: str
    values: tuple[float, ...]
    labels: tuple[str, ...]


def parse_axis(text: str) -> Axis:
    """``delay=0,100ms,250ms`` → Axis("delay", (0.0, 0.1, 0.25), labels)."""
    name, sep, raw = text.partition("=")
    if not sep or not raw:
        raise SweepError(f"grid axis {text!r}: expected name=v1,v2,…")
    values, labels = [], []
    for item in raw.split(","):
        m = re.fullmatch(r"\s*([-+0-9.eE]+)\s*(ms|s|%)?\s*", item)
        if m is None:
            raise SweepError(f"grid axis {name}: cannot read value {item!r} (e.g. 250ms, 10%, 0.5)")
        values.append(float(m.group(1)) * _UNITS[m.group(2) or ""])
        labels.append(item.strip())
    return Axis(name.strip(), tuple(values), tuple(labels))


def overrides_for(point: dict[str, float]) -> list[str]:
    """Scenario overrides of one grid point. Impairment axes become one rule on every communication link."""
    rule: dict[str, Any] = {}
    sets = []
    for name, value in point.items():
        if name in _NET_AXES:
            rule[_NET_AXES[name]] = value
        else:
            sets.append(f"{name}={value!r}")
    if rule:
        if "jitter_s" in rule:
            rule["jitter"] = "uniform"
        inline = ", ".join(f"{k} = {json.dumps(v)}" for k, v in rule.items())
        sets += ["net.mode=emulated", f"net.links=[{{ {inline} }}]"]
    return sets


def check_metric(fam: Family, metric: str) -> None:
    """Refuse a metric the family does not compute, naming those it does."""
    if not fam.metric_names:
        raise SweepError(f"family {fam.name!r} defines no metrics to sweep")
    if metric not in fam.metric_names:
        raise SweepError(f"family {fam.name!r} has no metric {metric!r}; its metrics: {', '.join(fam.metric_names)}")


def check_axes(scenario: Path, axes: list[Axis], overrides: Sequence[str] = ()) -> None:
    """Refuse an axis that names no field of the scenario (an unknown table or key: the scenario refuses it, said
    of the axis) or whose values leave the scenario as it is, or all say the same. ``overrides`` apply first."""
    base = load_scenario(scenario, list(overrides)).model_dump(mode="json")
    for axis in axes:
        try:
            variants = [load_scenario(scenario, [*overrides, *overrides_for({axis.name: v})]).model_dump(mode="json")
                        for v in axis.values]
        except ConfigError as exc:  # an axis naming no field the scenario has: said of the axis, not of a --set
            raise SweepError(f"grid axis {axis.name!r}: {exc.problems[0][1]}") from None
        if all(v == base for v in variants):
            raise SweepError(f"grid axis {axis.name!r} changes nothing in {scenario.name}: sweep delay, loss, jitter "
                             "or a key of the scenario")
        if len(variants) > 1 and all(v == variants[0] for v in variants):
            raise SweepError(f"grid axis {axis.name!r}: every value gives the same scenario")


def check_grid(scenario: Path, axes: list[Axis], metric: str, overrides: Sequence[str] = ()) -> None:
    """Everything a sweep refuses, checked before its first point runs."""
    if not 1 <= len(axes) <= 2:
        raise SweepError(f"--grid given {len(axes)} times: a sweep maps one or two axes")
    check_metric(family(load_scenario(scenario, list(overrides)).run.family), metric)
    check_axes(scenario, axes, overrides)


def run_grid(
    scenario: Path, axes: list[Axis], mode: str, out: Path, metric: str,
    on_point: Callable[[dict[str, float]], None] | None = None, overrides: Sequence[str] = (),
) -> dict[str, Any]:
    """Run every point (``overrides`` first, then the point's); returns {"axes", "metric", "values" (nested as the
    grid), "points"}."""
    from gridswarm.coordinator.launch.launcher import launch, resolve

    check_grid(scenario, axes, metric, overrides)
    results = []
    shape = tuple(len(a.values) for a in axes)
    grid = np.full(shape, np.nan)
    for index in itertools.product(*(range(n) for n in shape)):
        point = {a.name: a.values[i] for a, i in zip(axes, index, strict=True)}
        folder = out / "_".join(f"{a.name}{a.labels[i]}" for a, i in zip(axes, index, strict=True)).replace("%", "pct")
        resolved = resolve(scenario, mode, [*overrides, *overrides_for(point)])  # type: ignore[arg-type]
        launch(resolved, folder)
        metrics = metrics_of(family(resolved.run.family), resolved, folder / "run.mcap")
        grid[index] = metrics[metric]
        results.append({"point": point, "folder": str(folder), "metrics": metrics})
        if on_point:
            on_point(point)
    return {"axes": [{"name": a.name, "values": list(a.values), "labels": list(a.labels)} for a in axes],
            "metric": metric, "values": grid.tolist(), "points": results}


def heat_map(result: dict[str, Any], path: Path) -> None:
    """One PNG: a heat map for two axes, a line for one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = np.array(result["values"], dtype=float)
    axes = result["axes"]
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    if len(axes) == 1:
        ax.plot(axes[0]["labels"], values, marker="o")
        ax.set_xlabel(axes[0]["name"])
        ax.set_ylabel(result["metric"])
    elif len(axes) == 2:
        image = ax.imshow(values, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(axes[1]["labels"])), axes[1]["labels"])
        ax.set_yticks(range(len(axes[0]["labels"])), axes[0]["labels"])
        ax.set_xlabel(axes[1]["name"])
        ax.set_ylabel(axes[0]["name"])
        middle = (np.nanmin(values) + np.nanmax(values)) / 2
        for (i, j), v in np.ndenumerate(values):
            ax.text(j, i, f"{v:.3g}", ha="center", va="center", color="black" if v > middle else "white", fontsize=8)
        fig.colorbar(image, ax=ax, label=result["metric"])
    else:
        raise SweepError("a heat map shows one or two axes")
    ax.set_title(f"{result['metric']} over the grid")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
